"""``rehab cmd | sub | record | router`` against real stations: replies and exit codes, the
table, event lines and JSON lines, a recorder killed with SIGKILL, two stations behind one
router, and the example client."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import queue
import re
import selectors
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import jsonschema
import pytest
import zenoh
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from console.bus import BusStation
from console.bus import config as bus_config
from console.bus.cli import render_event, render_table
from console.bus.client import StreamStats
from console.bus.recorder import BusRecorder, RecorderError
from console.bus.schemas import load_schema
from console.cli import main
from sim.devices import make_device
from sim.engine import Engine
from tests.bus_support import EXAMPLES, free_port, running_secure_station, wait_for

ROOT = Path(__file__).resolve().parents[1]
THERAPIST = str(EXAMPLES / "therapist.json5")


def read_line(stream: IO[str], timeout_s: float) -> str:
    """One line of a child's output, or '' if none came in time."""
    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        if not selector.select(timeout_s):
            return ""
    return stream.readline()


def rehab(*args: str, **kwargs: Any) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "console.cli", *args], cwd=ROOT, text=True, **kwargs
    )


@pytest.fixture
def engine() -> Engine:
    return Engine(make_device("myoshirt"), seed=0)


@contextlib.contextmanager
def read_only_station(engine: Engine, name: str, tmp_path: Path) -> Iterator[str]:
    """Station ``name`` with the secure defaults (no access control, commands off) on a free
    port; yields the endpoint clients connect to."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = tmp_path / f"{name}-read-only.json5"
    config.write_text(json.dumps({"listen": {"endpoints": [endpoint]}}))
    with BusStation(engine, name, zenoh_config=str(config)):
        yield endpoint


@pytest.fixture
def station(engine: Engine, tmp_path: Path) -> Iterator[tuple[BusStation, str]]:
    """Station ``bench1`` with the shipped secure configuration (commands on) on a free port."""
    with running_secure_station(engine, "bench1", tmp_path) as running:
        yield running


# -- cmd --------------------------------------------------------------------------------------------
def test_cmd_prints_the_reply_and_exits_by_it(engine, station, capsys):
    _, endpoint = station
    base = ["--connect", endpoint, "--zenoh-config", THERAPIST]
    assert main(["cmd", '{"op": "set_mode", "mode": "DFF"}', "--station", "bench1", *base]) == 0
    assert json.loads(capsys.readouterr().out) == {"ok": True}
    engine.tick()
    assert engine.device.mode == "DFF"
    assert (
        main(["cmd", '{"op": "set_params", "params": {"df_kp": -1}}', *base]) == 1
    )  # the only station
    reply = json.loads(capsys.readouterr().out)
    assert reply["ok"] is False and "df_kp must be within 0.0..5.0" in reply["error"]
    assert main(["cmd", '{"op": "stop"}', "--station", "nobody", "--timeout", "0.5", *base]) == 2
    assert json.loads(capsys.readouterr().out)["error"].startswith("no reply from rehab/nobody/cmd")


def test_cmd_without_a_station_lists_the_stations_alive(tmp_path, capsys):
    port = free_port()
    assert main(["cmd", '{"op": "stop"}', "--connect", f"tcp/127.0.0.1:{port}"]) == 2
    assert "cannot open a session" in capsys.readouterr().err


# -- status -----------------------------------------------------------------------------------------
def test_status_prints_each_stations_status_and_sub_points_to_it(engine, station, capsys):
    _, endpoint = station
    base = ["--connect", endpoint, "--zenoh-config", str(EXAMPLES / "viewer.json5")]
    assert main(["status", *base]) == 0  # every station alive: bench1
    status = json.loads(capsys.readouterr().out)
    assert status["station"] == "bench1" and status["device"] == engine.device.name
    assert status["run_state"] == "idle" and "params" in status
    assert main(["status", "--station", "nobody", "--timeout", "0.5", *base]) == 2
    assert "no status from nobody" in capsys.readouterr().err
    assert main(["sub", "rehab/*/status", *base]) == 2
    assert "use `rehab status`" in capsys.readouterr().err


# -- sub --------------------------------------------------------------------------------------------
def test_sub_json_lines_carry_each_sample(engine, station, capsys):
    _, endpoint = station
    engine.start_thread(realtime=True)
    try:
        code = main(
            [
                "sub",
                "--json",
                "--count",
                "20",
                "--duration",
                "10",
                "--connect",
                endpoint,
                "--zenoh-config",
                str(EXAMPLES / "viewer.json5"),
            ]
        )
    finally:
        engine.stop_loop()
    assert code == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 20
    check = jsonschema.Draft202012Validator(load_schema("state"))
    for line in lines:
        assert line["key"] == "rehab/bench1/state"
        check.validate(line["sample"])
    seqs = [line["sample"]["seq"] for line in lines]
    assert seqs == list(range(seqs[0], seqs[0] + 20))


def test_sub_ends_quietly_when_its_reader_has_gone(engine, station):
    """``rehab sub --json | head -2``: the reader closing the pipe ends the subscriber without a
    traceback (a BrokenPipeError traceback before), with the status of a tool SIGPIPE ends."""
    _, endpoint = station
    engine.start_thread(realtime=True)
    sub = rehab(
        *("sub", "--json", "--duration", "30", "--connect", endpoint),
        *("--zenoh-config", str(EXAMPLES / "viewer.json5")),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert sub.stdout is not None and sub.stderr is not None
        assert read_line(sub.stdout, 20.0).startswith('{"key":"rehab/bench1/state"')
        sub.stdout.close()  # as head does after its lines
        assert sub.wait(timeout=20) == 128 + signal.SIGPIPE
        errors = sub.stderr.read()
    finally:
        engine.stop_loop()
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    assert "Traceback" not in errors and "BrokenPipeError" not in errors, errors


def test_sub_table_shows_rate_drops_and_latest_values(engine, station, capsys):
    _, endpoint = station
    engine.start_thread(realtime=True)
    try:
        code = main(
            [
                "sub",
                "--duration",
                "1.5",
                "--interval",
                "5",
                "--connect",
                endpoint,
                "--zenoh-config",
                str(EXAMPLES / "viewer.json5"),
            ]
        )
    finally:
        engine.stop_loop()
    assert code == 0
    table = capsys.readouterr().out.strip().splitlines()
    rows = {line.split()[0]: line.split()[1:] for line in table}
    assert rows["station"] == ["bench1"]
    assert float(rows["rate_hz"][0]) > 0
    assert rows["drops"] == ["0"]
    assert rows["device"] == ["myoshirt"] and rows["alive"] == ["yes"]
    assert "actuators.motor" in rows and "force_meas_n" in rows


@contextlib.contextmanager
def switching_modes(engine: Engine) -> Iterator[None]:
    """The engine's loop running and its mode switched every 50 ms, so that events keep coming
    (a subscriber misses those sent before the station knows of it)."""
    stop = threading.Event()

    def switch() -> None:
        modes = ("DF", "IF")
        while not stop.wait(0.05):
            modes = modes[::-1]
            engine.submit({"op": "set_mode", "mode": modes[0]})

    engine.start_thread(realtime=True)
    thread = threading.Thread(target=switch, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5)
        engine.stop_loop()


EVENT_LINE = re.compile(
    r"^\d\d:\d\d:\d\d\.\d{3}  bench1  t=\d+\.\d{3}  (mode_changed  mode=(DF|IF)|"
    r"command_accepted  op=set_mode source=api args=\{\"mode\":\"(DF|IF)\"\})$"
)


def test_sub_without_json_prints_each_event_as_a_line(engine, station, capsys):
    """The table showed ``(no samples yet)`` for an event key while events arrived."""
    _, endpoint = station
    with switching_modes(engine):
        code = main(
            [
                *("sub", "rehab/*/event", "--count", "4", "--duration", "20"),
                *("--connect", endpoint, "--zenoh-config", str(EXAMPLES / "viewer.json5")),
            ]
        )
    assert code == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 4 and all(EVENT_LINE.match(line) for line in lines), lines
    assert "events on rehab/*/event, one line each" in captured.err


def test_sub_of_state_and_events_prints_the_table_and_event_lines(engine, tmp_path, capsys):
    with read_only_station(engine, "bench1", tmp_path) as endpoint, switching_modes(engine):
        code = main(
            [
                "sub",
                "rehab/bench1/*",
                "--duration",
                "1.6",
                "--interval",
                "0.5",
                "--connect",
                endpoint,
            ]
        )
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("station ") for line in lines) >= 3, lines  # each refresh
    assert sum(bool(EVENT_LINE.match(line)) for line in lines) >= 4, lines


def test_an_event_line_quotes_values_with_spaces():
    line = render_event(
        "rehab/s1/event",
        {
            "seq": 3,
            "station": "s1",
            "kind": "command_rejected",
            "t": 1.5,
            "wall_ns": 1_760_000_000_123_456_789,
            "data": {"op": "start", "reason": "start refused: safety tripped", "source": "bus"},
        },
    )
    assert re.fullmatch(
        r"\d\d:\d\d:\d\d\.123  s1  t=1\.500  command_rejected  op=start "
        r'reason="start refused: safety tripped" source=bus',
        line,
    ), line


def test_the_table_counts_drops_from_seq_gaps():
    stats = {"a": StreamStats(), "b": StreamStats()}
    for seq in (1, 2, 5, 6):
        stats["a"].update(
            {"seq": seq, "device": "myoshirt", "actuators": {"motor": 1.5}}, now_s=10.0
        )
    stats["b"].update(
        {"seq": 9, "device": "raupex", "safety": {"state": "estop", "reason": "pressed"}},
        now_s=10.5,
    )
    stats["b"].update({"seq": 1, "device": "raupex"}, now_s=10.6)  # restarted
    rows = {
        line.split()[0]: line.split()[1:] for line in render_table(stats, now_s=10.6).splitlines()
    }
    assert rows["station"] == ["a", "b"]
    assert rows["drops"] == ["2", "0"]
    assert rows["rate_hz"] == ["6.7", "20.0"]  # 4 samples in 0.6 s, 2 in 0.1 s
    assert rows["actuators.motor"] == ["1.5", "-"]
    assert stats["b"].restarts == 1


def test_a_stream_just_joined_reads_its_rate_not_half_of_it():
    """Half a second into a 200 Hz stream the table says about 200 Hz, and still does a second
    later; it said 100 Hz at first, counting half a second's samples against a whole one."""
    stats = StreamStats(window_s=1.0)
    for seq in range(1, 101):
        stats.update({"seq": seq}, now_s=seq / 200.0)
    assert stats.rate_hz(now_s=0.5) == pytest.approx(200.0, rel=0.02)
    for seq in range(101, 301):
        stats.update({"seq": seq}, now_s=seq / 200.0)
    assert stats.rate_hz(now_s=1.5) == pytest.approx(200.0, rel=0.02)
    assert StreamStats().rate_hz(now_s=3.0) == 0.0  # nothing received


# -- record -----------------------------------------------------------------------------------------
def records_of(path: Path) -> tuple[dict[str, str], list[tuple[str, dict[str, Any]]], bool]:
    """(schema name -> encoding, (topic, message) list, whether the tail was torn) via mcap's reader."""
    schemas: dict[str, str] = {}
    channels: dict[int, str] = {}
    messages: list[tuple[str, dict[str, Any]]] = []
    torn = False
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.name] = record.encoding
                elif isinstance(record, Channel):
                    assert record.message_encoding == "json"
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    messages.append((channels[record.channel_id], json.loads(record.data)))
        except Exception:  # the record a SIGKILL cut in half
            torn = True
    return schemas, messages, torn


def last_log_time_ns(path, topic):
    """log_time of the last readable message on ``topic`` in a (possibly torn) MCAP file."""
    last = 0
    with open(path, "rb") as stream:
        channels = {}
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and channels.get(record.channel_id) == topic:
                    last = max(last, record.log_time)
        except Exception:  # the record a SIGKILL cut in half
            pass
    return last


def test_a_killed_recorder_loses_at_most_the_last_second(engine, station, tmp_path):
    bus, endpoint = station
    out = tmp_path / "killed.mcap"
    engine.start_thread(realtime=True)
    recorder = rehab(
        "record",
        str(out),
        "--connect",
        endpoint,
        "--zenoh-config",
        str(EXAMPLES / "viewer.json5"),
        stderr=subprocess.PIPE,
    )
    try:
        assert recorder.stderr is not None
        assert read_line(recorder.stderr, 60.0).startswith("recording rehab/*/state, rehab/*/event")
        assert wait_for(lambda: bus.has_subscribers, 10.0)
        assert engine.submit({"op": "set_mode", "mode": "DF"}).ok  # taken whatever the safety state
        time.sleep(2.5)
        killed_ns = time.time_ns()
        os.kill(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        engine.stop_loop()
        if recorder.poll() is None:
            recorder.kill()
    schemas, messages, _ = records_of(out)
    assert schemas == {
        "rehab.bus.State": "jsonschema",
        "rehab.bus.Event": "jsonschema",
        "rehab.bus.Status": "jsonschema",
    }
    states = [m for topic, m in messages if topic == "/bench1/state"]
    events = [m for topic, m in messages if topic == "/bench1/event"]
    check = jsonschema.Draft202012Validator(load_schema("state"))
    for state in states:
        check.validate(state)
    seqs = [s["seq"] for s in states]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # nothing missing before the cut
    # Loss is judged on the recorder's own clock (log_time = when it received the sample): on
    # a loaded machine delivery itself may lag, which is not data the recorder lost.
    assert (killed_ns - last_log_time_ns(out, "/bench1/state")) < 1.0e9
    assert "mode_changed" in [e["kind"] for e in events]
    assert any(topic == "/bench1/status" for topic, _ in messages)


def test_a_recording_that_ends_normally_has_its_summary(engine, station, tmp_path):
    _, endpoint = station
    out = tmp_path / "clean.mcap"
    engine.start_thread(realtime=True)
    try:
        assert (
            main(
                [
                    "record",
                    str(out),
                    "--duration",
                    "1.5",
                    "--station",
                    "bench1",
                    "--connect",
                    endpoint,
                    "--zenoh-config",
                    str(EXAMPLES / "viewer.json5"),
                ]
            )
            == 0
        )
    finally:
        engine.stop_loop()
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = [channel.topic for _, channel, _ in reader.iter_messages()]
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(topics) > 0
    assert set(topics) <= {"/bench1/state", "/bench1/event", "/bench1/status"}


# -- router: several stations -----------------------------------------------------------------------
def test_two_stations_behind_one_router_reach_one_subscriber(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = rehab("router", "--listen", endpoint, stdout=subprocess.PIPE)
    engines = {
        name: Engine(make_device("myoshirt"), seed=i) for i, name in enumerate(("north", "south"))
    }
    stations: list[BusStation] = []
    try:
        assert router.stdout is not None
        assert read_line(router.stdout, 60.0).startswith("router ")
        behind = tmp_path / "behind.json5"
        behind.write_text(
            json.dumps({"listen": {"endpoints": []}, "connect": {"endpoints": [endpoint]}})
        )
        for name, eng in engines.items():
            stations.append(BusStation(eng, name, zenoh_config=str(behind)))
            stations[-1].start()
        seen: queue.SimpleQueue[str] = queue.SimpleQueue()
        with zenoh.open(bus_config.client_config(None, [endpoint])) as session:
            session.declare_subscriber("rehab/*/state", lambda s: seen.put(str(s.key_expr)))
            assert wait_for(lambda: all(s.has_subscribers for s in stations), 10.0)
            for _ in range(20):
                for eng in engines.values():
                    eng.tick()
            keys: set[str] = set()
            deadline = time.monotonic() + 5.0
            while len(keys) < 2 and time.monotonic() < deadline:
                with contextlib.suppress(queue.Empty):
                    keys.add(seen.get(timeout=0.1))
        assert keys == {"rehab/north/state", "rehab/south/state"}
    finally:
        for bus in stations:
            bus.close()
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=20) == 0


def test_the_recorder_keeps_only_station_samples(tmp_path):
    with BusRecorder(tmp_path / "r.mcap") as recorder:
        assert recorder.write("rehab/s1/state", b'{"seq": 1, "wall_ns": 5}', receive_ns=7)
        assert not recorder.write("rehab/s1/other", b'{"seq": 1}')
        assert not recorder.write("elsewhere/s1/state", b'{"seq": 1}')
        assert not recorder.write("rehab/s1/state", b"not json")
        assert (recorder.messages, recorder.skipped) == (1, 3)
    with open(tmp_path / "r.mcap", "rb") as stream:
        [(_, channel, message)] = list(make_reader(stream).iter_messages())
    assert (channel.topic, message.log_time, message.publish_time) == ("/s1/state", 7, 5)
    with pytest.raises(RecorderError, match="flush_interval_s must be within"):
        BusRecorder(tmp_path / "x.mcap", flush_interval_s=0)


# -- the example client ----------------------------------------------------------------------------
def test_the_example_client_takes_zenoh_config_with_its_endpoints(station, tmp_path, capsys):
    """It took ``--config`` (every rehab tool says ``--zenoh-config``) and connected to
    tcp/127.0.0.1:7447 whatever the file said."""
    _, endpoint = station
    spec = importlib.util.spec_from_file_location("bus_client", ROOT / "examples" / "bus_client.py")
    assert spec is not None and spec.loader is not None
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    config = tmp_path / "viewer.json5"
    config.write_text(
        (EXAMPLES / "viewer.json5").read_text().replace(bus_config.DEFAULT_ENDPOINT, endpoint)
    )
    for option in ("--zenoh-config", "--config"):  # the former name still works
        args = example.parse_args([option, str(config), "--seconds", "0.2"])
        assert (args.connect, args.zenoh_config) == (None, str(config))
        assert example.main(args.connect, args.zenoh_config, args.seconds, args.command) == 0
        out = capsys.readouterr().out
        assert "stations alive: bench1" in out and "bench1: myoshirt mode" in out
    with pytest.raises(SystemExit):
        example.parse_args(["--help"])
    usage = capsys.readouterr().out
    assert "--zenoh-config FILE" in usage and "--config" not in usage.replace("--zenoh-config", "")
