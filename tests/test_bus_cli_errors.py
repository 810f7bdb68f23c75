"""What a user of ``rehab sub | record | cmd | status | router`` sees when something is wrong:
one line naming the bad value and status 2, no Rust source paths, no file left behind, and
a ``rehab cmd`` status that tells a station's rejection (1) from no reply (2) with a message
that says what happened."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from console.bus import config as bus_config
from console.bus.client import exchange_command, open_session
from console.cli import main
from sim.devices import make_device
from sim.engine import Engine
from tests.bus_support import EXAMPLES, free_port, running_secure_station
from tests.test_bus_cli import read_only_station

THERAPIST = str(EXAMPLES / "therapist.json5")
VIEWER = str(EXAMPLES / "viewer.json5")
BAD = "notanendpoint"


@pytest.fixture
def station(tmp_path: Path) -> Iterator[str]:
    """Station ``bench1``, secured with the shipped configuration, commands on; its endpoint."""
    with running_secure_station(Engine(make_device("myoshirt"), seed=0), "bench1", tmp_path) as (
        _,
        endpoint,
    ):
        yield endpoint


@pytest.fixture
def commands_off(tmp_path: Path) -> Iterator[str]:
    """Station ``bench2`` with the secure defaults (commands off); its endpoint."""
    with read_only_station(Engine(make_device("myoshirt"), seed=1), "bench2", tmp_path) as end:
        yield end


def one_line(text: str) -> str:
    """The only line of ``text`` (fails on more), checked for Rust source locations."""
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    assert ".cargo" not in text and ".rs:" not in text, text
    return lines[0]


# -- bad endpoints ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["status", "--connect", BAD],
        ["cmd", '{"op": "stop"}', "--connect", BAD],
        ["record", "{out}", "--connect", BAD],
        ["sub", "--connect", BAD],
        ["sub", "--connect", "tcp/127.0.0.1:7447", "--connect", BAD],
        ["router", "--listen", BAD],
    ],
    ids=["status", "cmd", "record", "sub", "sub-second", "router"],
)
def test_a_bad_endpoint_is_named_in_one_line(argv, tmp_path, capsys):
    out = tmp_path / "out.mcap"
    argv = [str(out) if a == "{out}" else a for a in argv]
    assert main(argv) == 2
    line = one_line(capsys.readouterr().err)
    option = "--listen" if argv[0] == "router" else "--connect"
    assert line == (
        f"rehab: {option} 'notanendpoint' is not a Zenoh endpoint: expected "
        "<protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447"
    )
    assert not out.exists()


def test_an_endpoint_without_a_usable_port_is_named_too(capsys):
    assert main(["status", "--connect", "tcp/127.0.0.1"]) == 2
    assert "--connect 'tcp/127.0.0.1' is not a Zenoh endpoint (no port)" in one_line(
        capsys.readouterr().err
    )
    assert main(["cmd", "{}", "--connect", "tcp/127.0.0.1:99999"]) == 2
    assert "(port 99999 is beyond 65535)" in one_line(capsys.readouterr().err)


def test_zenoh_errors_reach_the_user_without_rust_source_paths(tmp_path, capsys):
    bad_file = tmp_path / "client.json5"
    bad_file.write_text('{ mode: "client", connect: { endpoints: ["bogus"] } }')
    assert main(["sub", "--zenoh-config", str(bad_file)]) == 2
    line = one_line(capsys.readouterr().err)
    assert f"{bad_file} is not a valid Zenoh configuration" in line
    assert "Endpoints must be of the form" in line and "bogus (line 1, column" in line
    assert main(["sub", "rehab//state"]) == 2
    assert "KEYEXPR 'rehab//state' is not a key expression: Invalid Key Expr" in one_line(
        capsys.readouterr().err
    )
    port = free_port()
    assert main(["status", "--connect", f"tcp/127.0.0.1:{port}"]) == 2
    assert one_line(capsys.readouterr().err).endswith(
        f"(Unable to connect to any of [Single(tcp/127.0.0.1:{port})]!)"
    )


# -- record ----------------------------------------------------------------------------------------
def test_a_recorder_that_cannot_connect_leaves_no_file(tmp_path, capsys):
    out = tmp_path / "new.mcap"
    unreachable = f"tcp/127.0.0.1:{free_port()}"
    assert main(["record", str(out), "--connect", unreachable]) == 2
    assert "cannot open a session to" in one_line(capsys.readouterr().err)
    assert not out.exists()
    kept = tmp_path / "kept.mcap"
    kept.write_bytes(b"the user's own file")
    assert main(["record", str(kept), "--connect", unreachable]) == 2
    assert main(["record", str(kept), "--connect", BAD]) == 2
    assert kept.read_bytes() == b"the user's own file"
    assert main(["record", str(out), "--flush-interval", "0"]) == 2
    assert "--flush-interval must be a positive number, got 0.0" in capsys.readouterr().err
    assert not out.exists()


# -- cmd: rejected (1) or no reply (2) -------------------------------------------------------------
def run_cmd_quickly(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``rehab cmd`` with a 5 s timeout that must return well before it; (status, error)."""
    started = time.monotonic()
    code = main(["cmd", '{"op": "stop"}', "--timeout", "5", *argv])
    assert time.monotonic() - started < 2.5  # it says so at once, it does not wait the 5 s
    reply = json.loads(one_line(capsys.readouterr().out))
    assert reply["ok"] is False
    return code, reply["error"]


def test_cmd_says_at_once_that_nobody_serves_commands_there(station, commands_off, capsys):
    code, error = run_cmd_quickly(
        ["--station", "nosuch", "--connect", station, "--zenoh-config", THERAPIST], capsys
    )
    assert code == 2
    assert error == (
        "no reply from rehab/nosuch/cmd: nobody serves commands at that key, so no queryable "
        "answered; no station 'nosuch' is alive on the bus (stations alive: bench1)"
    )
    code, error = run_cmd_quickly(["--connect", commands_off], capsys)  # the only one
    assert code == 2
    assert error.endswith(
        "no queryable answered; station 'bench2' runs with its command channel off (rehab "
        "serve without --bus-commands)"
    )
    code, error = run_cmd_quickly(["--connect", station, "--zenoh-config", VIEWER], capsys)
    assert code == 2
    assert error.endswith(
        "station 'bench1' serves commands to its therapist role only, and these credentials "
        "are not that role's"
    )
    assert "within" not in error


def test_a_command_over_the_message_limit_gets_no_reply_and_exit_2(station, capsys):
    big = json.dumps({"op": "estop", "reason": "x" * (2 << 20)})
    base = ["--station", "bench1", "--connect", station, "--zenoh-config", THERAPIST]
    assert main(["cmd", big, "--timeout", "0.5", *base]) == 2
    error = json.loads(capsys.readouterr().out)["error"]
    assert error.startswith("no reply from rehab/bench1/cmd within 0.5 s: the query timed out")
    assert f"the command is {len(big)} bytes, over the 1048576" in error
    # One below the session's limit reaches the station, which rejects it: status 1.
    assert main(["cmd", json.dumps({"op": "estop", "reason": "x" * 20_000}), *base]) == 1
    assert "the limit is 16384" in json.loads(capsys.readouterr().out)["error"]


def test_the_message_limit_holds_after_a_first_oversized_message(station):
    """Zenoh's shared-memory transport carried every oversized message after the first (its
    pool is made on first use) past the 1 MiB limit: 2 MiB was dropped, then 8 MiB answered."""
    with open_session([station], THERAPIST) as session:
        for mib in (2, 8):
            outcome = exchange_command(
                session, "bench1", {"op": "estop", "reason": "x" * (mib << 20)}, 0.5
            )
            assert not outcome.answered, (mib, outcome.reply)
            assert "the query timed out" in outcome.reply["error"]
        assert exchange_command(session, "bench1", {"op": "stop"}).reply == {"ok": True}
    assert bus_config.get(bus_config.station_config(None), "transport/shared_memory/enabled") is (
        False
    )


# -- status and sub --------------------------------------------------------------------------------
def test_status_says_why_no_status_came(station, capsys):
    assert (
        main(["status", "--station", "nosuch", "--connect", station, "--zenoh-config", VIEWER]) == 2
    )
    assert one_line(capsys.readouterr().err) == (
        "rehab: no status from nosuch: no queryable answered on rehab/nosuch/status; no "
        "station 'nosuch' is alive on the bus (stations alive: bench1)"
    )


@pytest.mark.parametrize("count", ["0", "-3"])
def test_sub_refuses_a_count_that_is_not_positive(count, capsys):
    assert main(["sub", "--count", count]) == 2
    assert one_line(capsys.readouterr().err) == (
        f"rehab: --count must be a positive whole number, got {count}"
    )


def test_the_sub_table_refuses_a_key_it_could_never_show(capsys):
    assert main(["sub", "rehab/*/alive"]) == 2
    assert "matches neither: add --json to print its samples" in one_line(capsys.readouterr().err)
