"""Bus security: the shipped viewer/therapist policy on real sessions, and the check that
refuses the command channel on a configuration that does not secure it."""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from console.bus import BusSecurityError, BusStation
from console.bus import config as bus_config
from console.bus.client import (
    BusConnectError,
    alive_stations,
    get_status,
    open_session,
    send_command,
)
from sim.devices import make_device
from sim.engine import Engine
from tests.bus_support import EXAMPLES, running_secure_station


@pytest.fixture
def engine() -> Engine:
    return Engine(make_device("myoshirt"), seed=0)


@pytest.fixture
def secured(engine: Engine, tmp_path: Path) -> Iterator[tuple[BusStation, str]]:
    """The shipped station.json5 with commands on, on a free port."""
    with running_secure_station(engine, "ward3", tmp_path) as running:
        yield running


def role(name: str, endpoint: str) -> zenoh.Session:
    return open_session([endpoint], EXAMPLES / f"{name}.json5")


def states_seen(session: zenoh.Session, bus: BusStation, engine: Engine) -> list[dict[str, Any]]:
    got: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
    subscriber = session.declare_subscriber(
        "rehab/*/state", lambda s: got.put(json.loads(s.payload.to_bytes()))
    )
    deadline = time.monotonic() + 5.0
    while not bus.has_subscribers and time.monotonic() < deadline:
        time.sleep(0.01)
    for _ in range(25):
        engine.tick()
    samples: list[dict[str, Any]] = []
    try:
        while len(samples) < 5:
            samples.append(got.get(timeout=2.0))
    except queue.Empty:
        pass
    subscriber.undeclare()
    return samples


def test_the_viewer_reads_state_status_and_liveliness_but_cannot_command(engine, secured):
    bus, endpoint = secured
    with role("viewer", endpoint) as viewer:
        assert len(states_seen(viewer, bus, engine)) == 5
        status = get_status(viewer, "ward3")
        assert alive_stations(viewer) == ["ward3"]
        reply = send_command(viewer, "ward3", {"op": "estop"}, timeout_s=1.0)
    assert status is not None and status["bus"]["commands_enabled"] is True
    assert reply["ok"] is False and reply["error"].startswith("no reply")
    engine.tick()
    assert engine.supervisor.status.ok  # the query never reached the engine


def test_the_therapist_commands(engine, secured):
    bus, endpoint = secured
    with role("therapist", endpoint) as therapist:
        assert len(states_seen(therapist, bus, engine)) == 5
        assert send_command(therapist, "ward3", {"op": "estop", "reason": "therapist"}) == {
            "ok": True
        }
    engine.tick()
    assert engine.supervisor.status.state == "estop"
    assert engine.last_snapshot is not None and engine.last_snapshot.actuators["motor"] == 0.0


def test_nobody_may_publish_into_a_station_key(engine, secured):
    _, endpoint = secured
    with (
        role("viewer", endpoint) as viewer,
        role("therapist", endpoint) as therapist,
        role("viewer", endpoint) as watcher,
    ):
        forged: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        watcher.declare_subscriber("rehab/ward3/event", lambda s: forged.put(s.payload.to_bytes()))
        time.sleep(0.3)
        engine.submit({"op": "stop"})
        engine.tick()
        assert b"command_accepted" in forged.get(timeout=2.0)  # the watcher does get real events
        viewer.put("rehab/ward3/event", b'{"kind": "safety_reset"}')
        therapist.put("rehab/ward3/event", b'{"kind": "safety_reset"}')
        with pytest.raises(queue.Empty):
            forged.get(timeout=0.5)


@pytest.mark.parametrize("credentials", [None, {"user": "therapist", "password": "wrong"}])
def test_a_client_without_valid_credentials_gets_no_session(secured, credentials):
    _, endpoint = secured
    config = bus_config.client_config(None, [endpoint])
    if credentials is not None:
        config.insert_json5("transport/auth/usrpwd", json.dumps(credentials))
    with pytest.raises(zenoh.ZError):
        zenoh.open(config)
    with pytest.raises(BusConnectError, match="refused these credentials"):
        open_session([endpoint])


# -- the command-channel check ---------------------------------------------------------------------
def example(name: str = "station.json5") -> zenoh.Config:
    return bus_config.station_config(EXAMPLES / name)


def acl_of(config: zenoh.Config) -> dict[str, Any]:
    return bus_config.get(config, "access_control")


def with_acl(config: zenoh.Config, acl: dict[str, Any]) -> zenoh.Config:
    config.insert_json5("access_control", json.dumps(acl))
    return config


def test_the_shipped_station_configurations_may_carry_commands():
    assert bus_config.command_problems(example("station.json5"), "ward3") == []
    assert bus_config.command_problems(example("station-mtls.json5"), "ward3") == []


def grant_viewers_everything(acl: dict[str, Any]) -> dict[str, Any]:
    acl["rules"].append(
        {"id": "all", "permission": "allow", "messages": ["query"], "key_exprs": ["rehab/**"]}
    )
    acl["policies"].append({"rules": ["all"], "subjects": ["viewer"]})
    return acl


def therapist_by_interface(acl: dict[str, Any]) -> dict[str, Any]:
    acl["subjects"] = [
        s if s["id"] != "therapist" else {"id": "therapist", "interfaces": ["lo"]}
        for s in acl["subjects"]
    ]
    return acl


def cmd_rule_for_another_station(acl: dict[str, Any]) -> dict[str, Any]:
    for rule in acl["rules"]:
        if rule["id"] == "command-requests":
            rule["key_exprs"] = ["rehab/ward9/cmd"]
    return acl


def cmd_rule_egress_only(acl: dict[str, Any]) -> dict[str, Any]:
    for rule in acl["rules"]:
        if rule["id"] == "command-requests":
            rule["flows"] = ["egress"]
    return acl


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda acl: {**acl, "enabled": False}, "access_control.enabled must be true"),
        (lambda acl: {**acl, "default_permission": "allow"}, "default_permission must be 'deny'"),
        (grant_viewers_everything, "subjects ['viewer'] may query rehab/ward3/cmd"),
        (
            therapist_by_interface,
            "subject 'therapist' must be identified by authenticated usernames",
        ),
        (
            cmd_rule_for_another_station,
            "no access-control policy lets the 'therapist' subject query",
        ),
        (cmd_rule_egress_only, "no access-control policy lets the 'therapist' subject query"),
    ],
)
def test_policies_that_do_not_restrict_commands_to_therapists_are_refused(change, problem):
    config = example()
    config = with_acl(config, change(acl_of(config)))
    problems = bus_config.command_problems(config, "ward3")
    assert any(problem in p for p in problems), problems


def test_without_authentication_the_policy_does_not_count():
    config = example()
    config.insert_json5(
        "transport/auth/usrpwd",
        json.dumps({"user": None, "password": None, "dictionary_file": None}),
    )
    problems = bus_config.command_problems(config, "ward3")
    assert any("clients are not authenticated" in p for p in problems)
    assert any("must be identified by authenticated usernames" in p for p in problems)


def test_mutual_tls_counts_only_when_every_endpoint_is_tls():
    config = example("station-mtls.json5")
    config.insert_json5("listen/endpoints", json.dumps(["tls/0.0.0.0:7447", "tcp/127.0.0.1:7448"]))
    assert any(
        "clients are not authenticated" in p for p in bus_config.command_problems(config, "ward3")
    )


def test_a_client_mode_station_cannot_enforce_its_policy():
    config = example()
    config.insert_json5("mode", '"client"')
    assert any("mode is 'client'" in p for p in bus_config.command_problems(config, "ward3"))


def test_the_station_refuses_to_start_commands_on_an_insecure_file(engine, tmp_path):
    path = tmp_path / "open.json5"
    path.write_text('{listen: {endpoints: ["tcp/127.0.0.1:0"]}}')
    with pytest.raises(
        BusSecurityError, match=r"--bus-commands\) is refused: clients are not authenticated"
    ):
        BusStation(engine, "ward3", zenoh_config=str(path), commands_enabled=True)
    BusStation(engine, "ward3", zenoh_config=str(path))  # read-only is fine


def test_secure_defaults_listen_on_loopback_without_multicast(tmp_path):
    config = bus_config.station_config(None)
    assert bus_config.listen_endpoints(config) == ["tcp/127.0.0.1:7447"]
    assert bus_config.get(config, "scouting/multicast/enabled") is False
    assert bus_config.get(config, "mode") == "peer"
    client = bus_config.client_config(None)
    assert bus_config.get(client, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert bus_config.get(client, "scouting/multicast/enabled") is False
    # a file's own choices win over the defaults
    path = tmp_path / "lan.json5"
    path.write_text(
        '{scouting: {multicast: {enabled: true}}, listen: {endpoints: ["tcp/10.0.0.2:7447"]}}'
    )
    explicit = bus_config.station_config(path)
    assert bus_config.get(explicit, "scouting/multicast/enabled") is True
    assert bus_config.listen_endpoints(explicit) == ["tcp/10.0.0.2:7447"]
