"""Interrupted and killed protocol runs: exit status, the parts they leave, and reruns.

``rehab run`` stopped by a signal however it was started (a background job of a script starts
with SIGINT ignored), a rerun into the folder of an interrupted run (its parts moved aside, not
mixed or deleted), each part saying how its condition ended, and a SIGKILL of a run that
records in its own process (``--jobs 1``) leaving parts any MCAP reader opens.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from mcap.reader import make_reader

from protocols.recording import (
    END_METADATA,
    McapRecorder,
    PartEnd,
    finish_cut_part,
    part_end,
    read_messages,
)
from protocols.runner import run_protocol
from sim.engine import Engine

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"

LONG_STEPS = """\
[protocol]
name = "long_steps"
device = "myoshirt"
variant = "testbench"
seed = 7

[[tests]]
test = "step"
controllers = ["DF", "IF"]
exercise = { kind = "step", periods = 100 }
"""
"""Two conditions of the longest step exercise the device takes, several simulated minutes
each (about ten seconds of wall time): a signal sent once they record lands while they run."""


def _long_protocol(tmp_path: Path) -> Path:
    path = tmp_path / "long_steps.toml"
    path.write_text(LONG_STEPS)
    return path


def _ignore_sigint() -> None:
    """As a non-interactive shell starts a background job (``cmd &``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_run(
    protocol: Path, out: Path, jobs: int, only: list[str], ignore_sigint: bool = False
) -> subprocess.Popen[str]:
    """``rehab run`` in its own session (signals sent to it reach nobody else)."""
    argv = [sys.executable, "-m", "console.cli", "run", str(protocol), "--out", str(out)]
    argv += ["--jobs", str(jobs), *(a for prefix in only for a in ("--only", prefix))]
    return subprocess.Popen(
        argv,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_ignore_sigint if ignore_sigint else None,
    )


def _wait_recording(run: subprocess.Popen[str], parts: Path, count: int) -> None:
    """Until ``count`` parts each hold a state (flushed within 1 s of wall time)."""
    for _ in range(1200):
        recordings = sorted(parts.glob("*.mcap")) if parts.is_dir() else []
        if len(recordings) >= count and all(
            any(topic == "/state" for topic, _ in read_messages(r)) for r in recordings
        ):
            return
        assert run.poll() is None, run.communicate()
        time.sleep(0.1)
    raise AssertionError(f"no {count} recording conditions in {parts}")


def _ended(run: subprocess.Popen[str]) -> str:
    """The run's stderr once it has ended (killed if it would not)."""
    try:
        return run.communicate(timeout=120)[1]
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()


def _messages(path: Path) -> list[tuple[str, dict[str, Any]]]:
    """(topic, message) of a part, read by the seeking reader, which needs its summary."""
    with path.open("rb") as stream:
        return [
            (channel.topic, json.loads(message.data))
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


# -- signals ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("sig", "jobs", "status"),
    [
        (signal.SIGINT, 1, 130),
        (signal.SIGINT, 2, 130),
        (signal.SIGTERM, 1, 143),
        (signal.SIGTERM, 2, 143),
    ],
    ids=["SIGINT-jobs1", "SIGINT-jobs2", "SIGTERM-jobs1", "SIGTERM-jobs2"],
)
def test_a_signal_stops_a_run_started_with_sigint_ignored(
    tmp_path: Path, sig: signal.Signals, jobs: int, status: int
) -> None:
    """``rehab run ... &`` in a script starts with SIGINT ignored; ``kill -INT`` must still
    stop it with status 130 and no results, and each part says which signal stopped it (the
    workers get the signal the main process got). Before, the SIGINT was ignored and the run
    went on to write its results (status 0)."""
    out = tmp_path / "out"
    run = _start_run(_long_protocol(tmp_path), out, jobs, ["step/"], ignore_sigint=True)
    _wait_recording(run, out / "parts", count=jobs)
    os.kill(run.pid, sig)
    errors = _ended(run)
    assert run.returncode == status, errors
    assert "interrupted: no results written" in errors and "Traceback" not in errors
    assert not (out / "results.json").exists()
    parts = sorted((out / "parts").glob("*.mcap"))
    assert len(parts) == jobs
    for part in parts:
        assert part_end(part) == PartEnd("interrupted", sig.name), part.name


# -- reruns into the folder of an interrupted run -----------------------------------------------
def _interrupt_run_number(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """Let the ``n``-th condition (from 1) run 0.5 simulated s, then Ctrl-C it; run the others
    to their end."""
    real_run = Engine.run
    calls = [0]

    def run(self: Engine, duration_s: float | None = None, **kwargs: Any) -> None:
        calls[0] += 1
        if calls[0] != n:
            return real_run(self, duration_s, **kwargs)
        real_run(self, 0.5, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(Engine, "run", run)


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_rerun_moves_an_interrupted_runs_parts_aside_and_never_deletes_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An interrupted run's parts/ holds its only recordings. Before, a second interrupted run
    into the same folder overwrote some of them and left the others beside its own, and a
    complete rerun deleted them. Now each run starts in an empty parts/, the earlier one moved
    whole to parts.previous-N with a one-line notice."""
    bench, out = DATA / "myoshirt_bench_short.toml", tmp_path / "out"
    _interrupt_run_number(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        run_protocol(bench, out, only=["ramp/DFF", "ramp/IF"])
    first = _contents(out / "parts")
    assert sorted(first) == ["ramp_DFF.mcap", "ramp_IF.mcap"]
    assert "moved" not in capsys.readouterr().err, "nothing to move aside on a first run"

    _interrupt_run_number(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        run_protocol(bench, out, only=["ramp/IF"])
    assert _contents(out / "parts.previous-1") == first, "the first run's parts, untouched"
    assert sorted(_contents(out / "parts")) == ["ramp_IF.mcap"], "the second run's alone"
    second = _contents(out / "parts")
    err = capsys.readouterr().err
    assert f"{out / 'parts'} held an earlier run's recordings" in err
    assert str(out / "parts.previous-1") in err and err.count("\n") == 1

    monkeypatch.undo()
    run_protocol(bench, out, only=["ramp/IF"])
    assert (out / "results.json").exists() and not (out / "parts").exists()
    assert _contents(out / "parts.previous-1") == first
    assert _contents(out / "parts.previous-2") == second, "a complete rerun deletes nothing"


def test_a_run_stopped_while_it_writes_its_outputs_leaves_the_earlier_ones_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Stopped in its last seconds, while the recording is merged and the report drawn, a run
    used to leave its new results.json beside the earlier run's report and an earlier
    recording cut in the middle (no MCAP reader opened it). Now the outputs are written aside
    and moved into place only when all are complete; a stop before leaves the earlier ones
    byte for byte, and the next complete run replaces them."""
    import protocols.runner as runner

    bench, out = DATA / "myoshirt_bench_short.toml", tmp_path / "out"
    run_protocol(bench, out, only=["ramp/IF"])
    outputs = ("results.json", "report.md", "recording.mcap")
    earlier = {name: (out / name).read_bytes() for name in outputs}

    analysis = runner.analysis_for("myoshirt")
    real_report = analysis.write_report

    def stopped_while_reporting(protocol, results, document, folder: Path) -> None:
        real_report(protocol, results, document, folder)
        assert (folder / "recording.mcap").exists(), "the stop comes after the merge"
        raise KeyboardInterrupt

    monkeypatch.setattr(type(analysis), "write_report", staticmethod(stopped_while_reporting))
    with pytest.raises(KeyboardInterrupt):
        run_protocol(bench, out, only=["ramp/DFF"])
    assert {name: (out / name).read_bytes() for name in outputs} == earlier
    assert not (out / runner.STAGING).exists()
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["ramp_DFF.mcap"]

    monkeypatch.undo()
    (out / runner.STAGING).mkdir()  # as a killed run leaves it, half written
    (out / runner.STAGING / "results.json").write_text("{")
    run_protocol(bench, out, only=["ramp/DFF"])
    document = json.loads((out / "results.json").read_text())
    assert document["conditions"][0]["id"] == "ramp/DFF"
    assert not (out / runner.STAGING).exists()
    with (out / "recording.mcap").open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) > 0


def test_an_interrupted_part_says_so_where_a_finished_one_says_it_finished(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both parts end with the same stop events (session_stopped); before, nothing told a cut
    part from a complete one. Now the last event and an MCAP metadata record say how the
    condition ended, for the seeking reader and the streaming one alike."""
    out = tmp_path / "out"
    _interrupt_run_number(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        run_protocol(DATA / "myoshirt_bench_short.toml", out, only=["ramp/DFF", "ramp/IF"])
    expected = {
        "ramp_DFF.mcap": {"outcome": "finished", "reason": ""},
        "ramp_IF.mcap": {"outcome": "interrupted", "reason": "SIGINT"},
    }
    for name, end in expected.items():
        part = out / "parts" / name
        events = [m for topic, m in read_messages(part) if topic == "/event"]
        assert "session_stopped" in [e["kind"] for e in events], name
        assert events[-1]["kind"] == "condition_end" and events[-1]["data"] == end, name
        assert part_end(part) == PartEnd(**end), name
        with part.open("rb") as stream:
            records = list(make_reader(stream).iter_metadata())
        assert [(r.name, r.metadata) for r in records] == [(END_METADATA, end)], name


# -- SIGKILL ------------------------------------------------------------------------------------
def test_a_killed_single_process_run_leaves_parts_any_mcap_reader_opens(tmp_path: Path) -> None:
    """``kill -9`` of ``rehab run --jobs 1``: before, the part being written had no summary or
    footer and ``make_reader(f).iter_messages()`` failed (RecordLengthLimitExceeded), where a
    worker of ``--jobs 2`` closes its part when the kernel tells it its parent died. Now the
    run's guardian finishes the part from what had reached the disk, marked 'killed', and no
    process outlives that."""
    out = tmp_path / "out"
    run = _start_run(_long_protocol(tmp_path), out, 1, ["step/DF"])
    _wait_recording(run, out / "parts", count=1)
    helpers = psutil.Process(run.pid).children()
    os.kill(run.pid, signal.SIGKILL)
    _ended(run)
    assert run.returncode == -signal.SIGKILL
    _, alive = psutil.wait_procs(helpers, timeout=60)
    assert not alive, "a helper of the run outlived its work"
    [part] = (out / "parts").iterdir()
    messages = _messages(part)
    states = [m for topic, m in messages if topic == "/state"]
    assert len(states) >= 200, "at least what was flushed before the kill is kept"
    topic, last = messages[-1]
    assert topic == "/event" and last["kind"] == "condition_end"
    assert last["data"]["outcome"] == "killed"
    end = part_end(part)
    assert end is not None and end.outcome == "killed"
    assert not (out / "results.json").exists()


def _unclosed_recording(path: Path, messages: int) -> McapRecorder:
    """A recording of ``messages`` states and events flushed to disk one by one and left open,
    as a killed writer leaves it."""
    recorder = McapRecorder(path, flush_interval_s=0.0)
    for i in range(messages):
        t_s = i * 0.005
        recorder.write("/state", t_s, {"seq": i, "t": t_s, "x": float(i)})
        if i % 10 == 0:
            recorder.write("/event", t_s, {"kind": "tick", "t": t_s, "data": {"i": i}})
    return recorder


@pytest.mark.parametrize("cut", ["whole", "mid_record", "in_header"])
def test_finishing_a_cut_part_keeps_every_message_that_reached_the_disk(
    tmp_path: Path, cut: str
) -> None:
    """A kill never corrupts what was recorded: the finished part holds exactly the messages a
    streaming reader recovers from the cut one, in order, then the 'killed' marker."""
    source = tmp_path / "source.mcap"
    recorder = _unclosed_recording(source, 300)
    data = source.read_bytes()
    recorder.close()
    length = {"whole": len(data), "mid_record": len(data) - 37, "in_header": 5}[cut]
    part = tmp_path / "part.mcap"
    part.write_bytes(data[:length])
    recovered = list(read_messages(part))
    assert (len(recovered) > 300) == (cut != "in_header")

    assert finish_cut_part(part)
    messages = _messages(part)
    assert messages[:-1] == recovered
    assert messages[-1][1]["kind"] == "condition_end"
    assert part_end(part) == PartEnd("killed", messages[-1][1]["data"]["reason"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.mcap", "source.mcap"]
    finished = part.read_bytes()
    assert not finish_cut_part(part) and part.read_bytes() == finished, "closed: left alone"


def test_finishing_a_part_killed_while_closing_keeps_its_own_end(tmp_path: Path) -> None:
    """Killed after its end marker was written but before the summary: the marker (here
    'interrupted') still says how the condition ended, once."""
    source = tmp_path / "source.mcap"
    _unclosed_recording(source, 50).close(PartEnd("interrupted", "SIGTERM"))
    with source.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    [marker] = summary.metadata_indexes
    part = tmp_path / "part.mcap"
    part.write_bytes(source.read_bytes()[: marker.offset + marker.length])  # no summary yet
    assert finish_cut_part(part)
    assert part_end(part) == PartEnd("interrupted", "SIGTERM")
    ends = [m for topic, m in _messages(part) if m.get("kind") == "condition_end"]
    assert [e["data"] for e in ends] == [{"outcome": "interrupted", "reason": "SIGTERM"}]


def test_ctrl_c_while_the_command_loads_ends_it_without_a_traceback(monkeypatch, capsys) -> None:
    """Ctrl-C in the first second of ``rehab run`` (its libraries loading) printed a
    KeyboardInterrupt traceback from inside scipy's import."""
    from console import cli

    def interrupted(name: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert cli.main(["run", "x.toml", "--out", "x"]) == 128 + signal.SIGINT
    assert capsys.readouterr().err == "interrupted\n"


def test_sigint_while_the_command_loads_stops_it_though_its_parent_ignored_sigint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A script's background job starts with SIGINT ignored, and ``kill -INT`` in the first
    second of ``rehab run`` was ignored too: the run went on and exited 0. A SIGINT landing
    while the command loads now ends it before anything starts."""
    import importlib

    from console import cli

    real_import = importlib.import_module

    def import_then_interrupt(name: str):
        module = real_import(name)
        os.kill(os.getpid(), signal.SIGINT)
        return module

    monkeypatch.setattr(cli.importlib, "import_module", import_then_interrupt)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        out = tmp_path / "out"
        status = cli.main(["run", str(DATA / "myoshirt_bench_short.toml"), "--out", str(out)])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status == 128 + signal.SIGINT
    assert capsys.readouterr().err == "interrupted\n"
    assert not out.exists()


@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("a_file", "exists and is not a folder"),
        ("a_file/below", "a_file is not a folder"),
    ],
)
def test_an_output_folder_that_cannot_be_one_is_refused_before_the_run(
    tmp_path: Path, out: str, message: str
) -> None:
    (tmp_path / "a_file").write_text("not a folder")
    bench = str(DATA / "myoshirt_bench_short.toml")
    done = subprocess.run(
        [sys.executable, "-m", "console.cli", "run", bench, "--out", str(tmp_path / out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith(f"error: --out {tmp_path / out}: ")
    assert message in done.stderr and "Traceback" not in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
