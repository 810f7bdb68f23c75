"""The bus station on real Zenoh sessions over loopback TCP: state, events, status, commands,
the emergency stop and liveliness.

Most tests tick the engine by hand (``engine.tick()``), so what each sample must contain is
known exactly and no test depends on the machine's speed; the gap test paces the loop to the
wall clock as ``rehab serve`` does.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import queue
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import zenoh

from console.bus import BusConfigError, BusSecurityError, BusStation
from console.bus import config as bus_config
from console.bus.client import get_status, send_command
from console.bus.payloads import encode, state_payload
from console.bus.schemas import load_schema
from console.bus.station import BusStartError
from sim.devices import make_device
from sim.engine import Engine, Snapshot
from sim.safety import SafetyStatus
from tests.bus_support import EXAMPLES, free_port, secure_config, wait_for

ROOT = Path(__file__).resolve().parents[1]


def plain_config(tmp_path: Path, port: int) -> Path:
    path = tmp_path / "station.json5"
    path.write_text(json.dumps({"listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]}}))
    return path


def client(port: int, role: str | None = None) -> zenoh.Session:
    path = None if role is None else EXAMPLES / f"{role}.json5"
    return zenoh.open(bus_config.client_config(path, [f"tcp/127.0.0.1:{port}"]))


class Collector:
    """Subscriber that keeps every JSON sample of a key expression."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.samples: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self.subscriber = session.declare_subscriber(
            key, lambda s: self.samples.put(json.loads(s.payload.to_bytes()))
        )

    def take(self, n: int, timeout_s: float = 5.0) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        deadline = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                out.append(self.samples.get(timeout=0.05))
        return out

    def drain(self, settle_s: float = 0.3) -> list[dict[str, Any]]:
        out = []
        while True:
            try:
                out.append(self.samples.get(timeout=settle_s))
            except queue.Empty:
                return out


def validator(name: str) -> jsonschema.Draft202012Validator:
    schema = load_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture
def engine() -> Engine:
    return Engine(make_device("myoshirt"), seed=0)


@pytest.fixture
def snapshots(engine: Engine) -> dict[int, Snapshot]:
    seen: dict[int, Snapshot] = {}
    engine.add_observer(lambda s: seen.__setitem__(s.seq, s))
    return seen


@pytest.fixture
def station(engine: Engine, tmp_path: Path) -> Iterator[tuple[BusStation, int]]:
    port = free_port()
    bus = BusStation(engine, "bench1", zenoh_config=str(plain_config(tmp_path, port)))
    bus.start()
    yield bus, port
    bus.close()


@pytest.fixture
def secure_station(engine: Engine, tmp_path: Path) -> Iterator[tuple[BusStation, int]]:
    port = free_port()
    bus = BusStation(
        engine, "bench1", zenoh_config=str(secure_config(tmp_path, port)), commands_enabled=True
    )
    bus.start()
    yield bus, port
    bus.close()


def test_state_samples_follow_the_schema_and_carry_each_published_tick(engine, snapshots, station):
    bus, port = station
    with client(port) as session:
        states = Collector(session, "rehab/*/state")
        assert wait_for(lambda: bus.has_subscribers)
        for _ in range(50):
            engine.tick()
        samples = states.take(10)
    check = validator("state")
    assert len(samples) == 10  # 200 Hz of a 1 kHz loop: every 5th of 50 ticks
    for sample in samples:
        check.validate(sample)
        snap = snapshots[sample["tick"]]
        assert sample["device"] == "myoshirt" and sample["mode"] == snap.mode == "IF"
        assert sample["t"] == pytest.approx(snap.t_s)
        assert sample["wall_ns"] == snap.wall_ns
        assert sample["safety"] == {"state": "ok", "reason": None, "category": None, "clamped": []}
        assert sample["actuators"] == dict(snap.actuators)
        assert sample["force_meas_n"] == pytest.approx(snap.signals["force_meas_n"])
    seqs = [s["seq"] for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + 10))
    assert [b["tick"] - a["tick"] for a, b in itertools.pairwise(samples)] == [5] * 9


def test_a_tripped_or_clamped_state_says_so_in_its_safety(engine):
    """A client sees a trip's reaction (hold or drives off) and every clamped drive per sample,
    as the event stream reports them, and the sample still follows the schema."""
    check = validator("state")
    snap = engine.tick()
    clamped = state_payload(replace(snap, safety=SafetyStatus(clamped=("motor",))), 1)
    check.validate(clamped)
    assert clamped["safety"]["clamped"] == ["motor"] and clamped["safety"]["state"] == "ok"
    held = SafetyStatus("tripped", "shoulder flexion 132.6 deg", "hold")
    tripped = state_payload(replace(snap, safety=held), 2)
    check.validate(tripped)
    assert tripped["safety"]["category"] == "hold"


def test_seq_has_no_gaps_at_the_default_rate_in_real_time(engine, station):
    bus, port = station
    with client(port) as session:
        states = Collector(session, "rehab/bench1/state")
        assert wait_for(lambda: bus.has_subscribers)
        engine.run(duration_s=1.0, realtime=True)
        samples = states.take(200, timeout_s=10.0) + states.drain()
    assert len(samples) == 200  # 1 s at 200 Hz
    assert [s["seq"] for s in samples] == list(range(samples[0]["seq"], samples[0]["seq"] + 200))
    assert bus.samples_dropped == 0


def test_every_tick_at_the_full_rate(engine, tmp_path):
    port = free_port()
    with (
        BusStation(
            engine, "fast", zenoh_config=str(plain_config(tmp_path, port)), state_rate_hz=1000.0
        ) as bus,
        client(port) as session,
    ):
        states = Collector(session, "rehab/fast/state")
        assert wait_for(lambda: bus.has_subscribers)
        for _ in range(100):
            engine.tick()
        samples = states.take(100)
    assert [s["tick"] for s in samples] == list(range(samples[0]["tick"], samples[0]["tick"] + 100))


def test_status_answers_with_the_parameters_in_force(engine, station):
    _, port = station
    engine.tick()
    with client(port) as session:
        status = get_status(session, "bench1")
    assert status is not None
    validator("status").validate(status)
    assert status["station"] == "bench1" and status["device"] == "myoshirt"
    assert status["mode"] == "IF" and status["controller"] == "IF"
    assert status["params"] == engine.device.params.in_force()
    assert status["patient_profile_id"] == "participant"
    assert status["safety"] == {"state": "ok", "reason": None, "category": None}
    assert status["bus"]["state_rate_hz"] == 200.0 and status["bus"]["commands_enabled"] is False
    # What a client needs to send a valid set_params without learning it from refusals.
    support = status["param_specs"]["support_pct"]
    assert (support["minimum"], support["maximum"], support["unit"]) == (0.0, 100.0, "%")
    # A stalled engine shows as a last tick that stands still while the status answers.
    assert status["seq"] == engine.seq
    assert status["last_tick_wall_ns"] == engine.last_snapshot.wall_ns


def test_commands_are_validated_like_the_console_and_answered(engine, secure_station):
    _, port = secure_station
    check = validator("command_reply")
    with client(port, "therapist") as session:
        events = Collector(session, "rehab/bench1/event")
        accepted = send_command(
            session, "bench1", {"op": "set_mode", "mode": "DF", "id": 7, "source": "ui"}
        )
        rejected = {
            "unknown op": send_command(session, "bench1", {"op": "fly"}),
            "malformed": send_command(session, "bench1", b'{"op": "start"'),
            "oversized": send_command(
                session, "bench1", json.dumps({"op": "estop", "reason": "x" * 20_000})
            ),
            "wrong type": send_command(session, "bench1", {"op": "set_mode", "mode": 3}),
            "out of range": send_command(
                session, "bench1", {"op": "set_params", "params": {"support_pct": 500}}
            ),
            "unknown mode": send_command(session, "bench1", {"op": "set_mode", "mode": "turbo"}),
            "not an object": send_command(session, "bench1", b"[1, 2]"),
            "empty": send_command(session, "bench1", b""),
            # A shell argument with a byte that is not UTF-8, as argv hands it over.
            "not UTF-8": send_command(
                session, "bench1", b'{"op": "\xff"}'.decode(errors="surrogateescape")
            ),
        }
        engine.tick()
        received = events.take(11)
    assert accepted == {"ok": True, "id": 7}
    check.validate(accepted)
    for name, reply in rejected.items():
        check.validate(reply)
        assert reply["ok"] is False, name
    assert "'op' must be one of" in rejected["unknown op"]["error"]
    assert "not valid JSON" in rejected["malformed"]["error"]
    assert "limit is 16384" in rejected["oversized"]["error"]
    assert "must be text" in rejected["wrong type"]["error"]
    assert "support_pct must be within 0.0..100.0" in rejected["out of range"]["error"]
    assert "turbo" in rejected["unknown mode"]["error"]
    assert "not UTF-8" in rejected["not UTF-8"]["error"]
    assert engine.device.mode == "DF"
    check_event = validator("event")
    for event in received:
        check_event.validate(event)
    kinds = [e["kind"] for e in received]
    assert kinds.count("command_rejected") == 9
    assert kinds[-2:] == ["mode_changed", "command_accepted"]  # applied, then reported
    assert received[-2]["data"] == {"mode": "DF"}
    # The event names the command it answers by the client's own id.
    assert received[-1]["data"] == {
        "op": "set_mode",
        "source": "bus",
        "args": {"mode": "DF"},
        "id": 7,
    }
    assert [e["seq"] for e in received] == list(range(1, 12))
    assert {e["data"]["source"] for e in received if e["kind"] == "command_rejected"} == {"bus"}


def test_session_start_and_stop_are_events(engine, secure_station):
    _, port = secure_station
    with client(port, "therapist") as session:
        events = Collector(session, "rehab/bench1/event")
        assert send_command(session, "bench1", {"op": "start"}) == {"ok": True}
        engine.tick()
        assert send_command(session, "bench1", {"op": "stop"}) == {"ok": True}
        engine.tick()
        kinds = [e["kind"] for e in events.take(4)]
    assert kinds == ["session_started", "command_accepted", "session_stopped", "command_accepted"]


def test_estop_over_the_bus_zeroes_effort_from_the_next_tick(engine, snapshots, secure_station):
    _, port = secure_station
    with client(port, "therapist") as session:
        assert send_command(session, "bench1", {"op": "start"}) == {"ok": True}
        for _ in range(300):
            engine.tick()
        assert abs(engine.last_snapshot.actuators["motor"]) > 1.0  # the suit is pulling
        stopped_after = engine.seq
        assert send_command(session, "bench1", {"op": "estop", "reason": "bus test"}) == {
            "ok": True
        }
        for _ in range(20):
            engine.tick()
        status = get_status(session, "bench1")
    after = [snapshots[seq] for seq in range(stopped_after + 1, engine.seq + 1)]
    assert all(s.actuators["motor"] == 0.0 for s in after)
    assert all(s.safety.state == "estop" and s.safety.reason == "bus test" for s in after)
    assert after[-1].run_state == "paused"
    assert status is not None
    assert status["safety"] == {"state": "estop", "reason": "bus test", "category": "torque_off"}


def test_a_malformed_estop_over_the_bus_still_stops(engine, snapshots, secure_station):
    _, port = secure_station
    with client(port, "therapist") as session:
        assert send_command(session, "bench1", {"op": "start"}) == {"ok": True}
        for _ in range(300):
            engine.tick()
        stopped_after = engine.seq
        reply = send_command(session, "bench1", b'{"op": "estop", "reason": 5, "id": 7}')
        for _ in range(5):
            engine.tick()
    assert reply == {"ok": True, "id": 7}
    after = [snapshots[seq] for seq in range(stopped_after + 1, engine.seq + 1)]
    assert all(s.actuators["motor"] == 0.0 and s.safety.state == "estop" for s in after)
    assert "field 'reason' must be text" in (after[-1].safety.reason or "")


def test_liveliness_token_appears_and_disappears_with_the_station(engine, tmp_path):
    port = free_port()
    router = zenoh.open(bus_config.router_config(None, [f"tcp/127.0.0.1:{port}"]))
    changes: queue.SimpleQueue[tuple[str, zenoh.SampleKind]] = queue.SimpleQueue()
    try:
        station_config = tmp_path / "behind.json5"
        station_config.write_text(
            json.dumps(
                {"listen": {"endpoints": []}, "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]}}
            )
        )
        watcher = client(port)
        watcher.liveliness().declare_subscriber(
            "rehab/*/alive", lambda s: changes.put((str(s.key_expr), s.kind)), history=True
        )
        bus = BusStation(engine, "bench7", zenoh_config=str(station_config))
        bus.start()
        assert changes.get(timeout=5) == ("rehab/bench7/alive", zenoh.SampleKind.PUT)
        bus.close()
        assert changes.get(timeout=5) == ("rehab/bench7/alive", zenoh.SampleKind.DELETE)
        bus.close()  # idempotent
        watcher.close()
    finally:
        router.close()


def test_a_station_that_cannot_listen_says_where(engine, station, tmp_path):
    _, port = station
    (tmp_path / "other").mkdir()
    other = BusStation(engine, "bench2", zenoh_config=str(plain_config(tmp_path / "other", port)))
    with pytest.raises(BusStartError, match=f"tcp/127.0.0.1:{port}"):
        other.start()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"station": "a/b"}, "station must be"),
        ({"station": "*"}, "station must be"),
        ({"station": ""}, "station must be"),
        ({"state_rate_hz": 0.0}, "state_rate_hz must be within"),
        ({"state_rate_hz": 1000.5}, "state_rate_hz must be within"),
        ({"state_rate_hz": float("nan")}, "state_rate_hz must be within"),
        ({"zenoh_config": "/nonexistent/zenoh.json5"}, "no such file"),
    ],
)
def test_bad_settings_are_refused_with_the_valid_range(engine, kwargs, message):
    args = {"station": "s1", **kwargs}
    with pytest.raises(BusConfigError, match=message):
        BusStation(engine, args.pop("station"), **args)


def test_the_command_channel_is_refused_on_the_default_configuration(engine):
    with pytest.raises(
        BusSecurityError, match=r"clients are not authenticated.*access_control.enabled"
    ):
        BusStation(engine, "s1", commands_enabled=True)


def test_the_command_queryable_is_absent_unless_enabled(engine, station):
    _, port = station
    with client(port) as session:
        reply = send_command(session, "bench1", {"op": "estop"}, timeout_s=0.5)
    assert reply["ok"] is False and reply["error"].startswith("no reply")
    assert engine.supervisor.status.ok


def test_payloads_are_strict_json():
    raw = {
        "a": float("nan"),
        "b": [float("inf"), 2],
        "c": np.float32(1.5),
        "d": {"e": -float("inf")},
    }
    assert encode(raw) == b'{"a":null,"b":[null,2],"c":1.5,"d":{"e":null}}'
    assert encode({"seq": 1, "t": 0.5}) == b'{"seq":1,"t":0.5}'


def test_nothing_is_encoded_while_nobody_subscribes_but_seq_counts_on(engine, station):
    bus, port = station
    for _ in range(50):
        engine.tick()
    assert wait_for(lambda: bus.backlog == 0)
    assert bus.samples_published == 0 and not bus.has_subscribers
    with client(port) as session:
        states = Collector(session, "rehab/bench1/state")
        assert wait_for(lambda: bus.has_subscribers)
        for _ in range(50):
            engine.tick()
        samples = states.take(10) + states.drain()
    assert [s["seq"] for s in samples] == list(range(11, 21))
    assert bus.samples_published == 10


def test_a_repeated_key_reaches_the_validator_as_sent():
    """Decoded here, the last ``op`` would win before the validator could see the repeat."""
    from console.bus.payloads import command_for_engine

    raw = b'{"op": "start", "op": "stop"}'
    assert command_for_engine(raw) == (raw, None)
    engine = Engine(make_device("myoshirt"))
    refused = engine.submit(command_for_engine(raw)[0], source="bus")
    assert not refused.ok and "'op' appears more than once" in (refused.error or "")
