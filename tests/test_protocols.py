"""Protocol files, the headless runner, results.json, the report and the recording."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import jsonschema
import psutil
import pytest
from mcap.reader import make_reader

from protocols.analysis import analysis_for
from protocols.myoshirt_analysis import (
    excess_deg_per_newton,
    paired_medians,
    participant_medians,
)
from protocols.recording import read_messages
from protocols.report_util import report_header
from protocols.runner import run_condition, run_protocol
from protocols.schema import ProtocolError, load_protocol
from tests.protocol_support import edited_copy

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
RESULTS_SCHEMA = json.loads((ROOT / "protocols" / "results.schema.json").read_text())


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("bench")
    document = run_protocol(DATA / "myoshirt_bench_short.toml", out, jobs=2)
    return out, document


@pytest.fixture(scope="module")
def tracking_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("tracking")
    document = run_protocol(DATA / "myoshirt_short.toml", out, jobs=2)
    return out, document


def _metrics(document: dict, test: str, controller: str, participant: str | None = None) -> dict:
    for c in document["conditions"]:
        if (c["test"], c["controller"], c["participant"]) == (test, controller, participant):
            return c["metrics"]
    raise KeyError((test, controller, participant))


# -- shipped protocol files -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["myoshirt_testbench.toml", "myoshirt_tracking.toml"])
def test_shipped_protocols_parse(name: str) -> None:
    protocol = load_protocol(ROOT / "protocols" / name)
    assert protocol.conditions


def test_tracking_protocol_matches_the_paper() -> None:
    protocol = load_protocol(ROOT / "protocols" / "myoshirt_tracking.toml")
    people = {c.participant.id: c.participant.profile for c in protocol.conditions if c.participant}
    assert len(people) == 5
    assert sum(p.sex == "female" for p in people.values()) == 1
    assert (
        min(p.mass_kg for p in people.values()) >= 53
        and max(p.mass_kg for p in people.values()) <= 80
    )
    assert (
        min(p.height_m for p in people.values()) >= 1.60
        and max(p.height_m for p in people.values()) <= 1.90
    )
    assert {c.controller for c in protocol.conditions} == {"DF", "IF", "unpowered"}
    freqs = protocol.conditions[0].exercise["frequencies_hz"]
    assert (
        min(freqs) == 0.1 and max(freqs) == 1.0 and protocol.conditions[0].exercise["periods"] >= 5
    )
    assert protocol.settings["support_pct"] == 70


# -- bad files ------------------------------------------------------------------------------------------------
BAD_FILES = {
    "missing_protocol": ("[[tests]]\ntest = 'ramp'\ncontrollers = ['DF']\n", "field 'protocol'"),
    "bad_device": (
        "[protocol]\nname = 'x'\ndevice = 'toaster'\n[[tests]]\ntest='ramp'\ncontrollers=['DF']\n",
        ":3: field 'protocol.device'",
    ),
    "bad_controller": (
        "[protocol]\nname = 'x'\ndevice = 'myoshirt'\n\n[[tests]]\ntest = 'ramp'\ncontrollers = ['DF', 'PID']\n",
        ":7: field 'tests[0].controllers': expected controllers from",
    ),
    "bad_type": (
        "[protocol]\nname = 'x'\ndevice = 'myoshirt'\nseed = 'one'\n[[tests]]\ntest='ramp'\ncontrollers=['DF']\n",
        ":4: field 'protocol.seed': expected an integer",
    ),
    "bad_participant": (
        "[protocol]\nname='x'\ndevice='myoshirt'\n[[tests]]\ntest='tracking'\ncontrollers=['IF']\n"
        "[[participants]]\nid='P1'\nsex='male'\nheight_m=1.8\nmass_kg=500.0\n",
        ":11: field 'participants[0].mass_kg': mass_kg must be within",
    ),
    "participant_wrong_type": (
        "[protocol]\nname='x'\ndevice='myoshirt'\n[[tests]]\ntest='tracking'\ncontrollers=['IF']\n"
        "[[participants]]\nid='P1'\nsex='male'\nheight_m=1.8\nmass_kg='heavy'\n",
        ":11: field 'participants[0].mass_kg': mass_kg must be a number, got str",
    ),
    "unknown_test": (
        "[protocol]\nname='x'\ndevice='myoshirt'\n[[tests]]\ntest='jump'\ncontrollers=['IF']\n",
        ":5: field 'tests[0].test'",
    ),
    "syntax": ("[protocol\nname='x'\n", "not valid TOML"),
    "tracking_without_participants": (  # ran, crashed in its report, left invalid results
        "[protocol]\nname='x'\ndevice='myoshirt'\n[[tests]]\ntest='tracking'\ncontrollers=['IF']\n",
        ":4: field 'tests[0]': expected [[participants]] tables: the tracking test is worn",
    ),
    "participant_repetitions_unread": (
        "[protocol]\nname='x'\ndevice='myoshirt'\n[[tests]]\ntest='tracking'\ncontrollers=['IF']\n"
        "[[participants]]\nid='P1'\nsex='male'\nheight_m=1.8\nmass_kg=80.0\nrepetitions=3\n",
        ":12: field 'participants[0].repetitions': expected no participant repetitions on myoshirt",
    ),
    "duplicate_condition": (
        "[protocol]\nname='x'\ndevice='myoshirt'\nvariant='testbench'\n[[tests]]\ntest='ramp'\ncontrollers=['IF']\n"
        "[[tests]]\ntest='ramp'\ncontrollers=['IF']\n",
        "condition 'ramp/IF' repeats",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_protocol_files_name_file_line_and_field(tmp_path: Path, case: str) -> None:
    text, fragment = BAD_FILES[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    message = str(info.value)
    assert str(path) in message
    assert fragment in message


def test_cli_reports_a_bad_file_and_exits_nonzero(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BAD_FILES["bad_controller"][0])
    proc = subprocess.run(
        [sys.executable, "-m", "console.cli", "run", str(path), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "tests[0].controllers" in proc.stderr
    assert not (tmp_path / "out" / "results.json").exists()


def _load_error(path: Path) -> str:
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    return str(info.value)


def test_a_misspelled_participant_key_is_named_at_its_own_line_with_the_closest_match(
    tmp_path: Path,
) -> None:
    # Line 18 (sex) of participant A becomes two lines: the typo is line 19.
    path = edited_copy(
        tmp_path,
        DATA / "myoshirt_short.toml",
        'sex = "female"\n',
        'sex = "female"\nimpairmnet = 0.5\n',
    )
    message = _load_error(path)
    assert f"{path}:19: field 'participants[0].impairmnet': unknown field" in message
    assert "did you mean 'impairment'?" in message


def test_a_renamed_participant_id_is_named_not_reported_as_the_next_participants_id(
    tmp_path: Path,
) -> None:
    path = edited_copy(tmp_path, DATA / "myoshirt_short.toml", 'id = "A"', 'idd = "A"')
    message = _load_error(path)
    assert f"{path}:17: field 'participants[0].idd': unknown field (did you mean 'id'?)" in message


def test_a_participants_own_exercises_are_refused_where_no_analysis_reads_them(
    tmp_path: Path,
) -> None:
    # Only RAUPEX's Table 4 gives each participant a list of exercises; on the Myoshirt the
    # list would be dropped silently and the run would not be the one the file describes.
    path = edited_copy(
        tmp_path, DATA / "myoshirt_short.toml", 'id = "A"\n', 'id = "A"\nexercises = ["Ex_13"]\n'
    )
    message = _load_error(path)
    assert f"{path}:18: field 'participants[0].exercises': expected no participant" in message
    assert "exercises on myoshirt" in message and "read on raupex" in message


def test_a_missing_participant_key_is_reported_at_that_participants_header(
    tmp_path: Path,
) -> None:
    # Participant A's [[participants]] header is line 16; B's id (line 23) must not be named.
    path = edited_copy(tmp_path, DATA / "myoshirt_short.toml", 'id = "A"\n', "")
    message = _load_error(path)
    assert f"{path}:16: field 'participants[0].id': expected a participant id (missing)" in message


@pytest.mark.parametrize("key", ["sex", "height_m", "mass_kg"])
def test_a_participant_without_their_body_is_refused(tmp_path: Path, key: str) -> None:
    """Sex, stature and mass size the simulated arm: none of them is filled in silently."""
    text = (DATA / "myoshirt_short.toml").read_text()
    lines = text.splitlines(keepends=True)
    first_key = next(i for i, line in enumerate(lines) if line.startswith(f"{key} ="))
    path = tmp_path / "edited.toml"
    path.write_text("".join(lines[:first_key] + lines[first_key + 1 :]))
    message = _load_error(path)
    assert f"{path}:16: field 'participants[0].{key}'" in message and "(missing)" in message


def test_a_bad_exercise_table_is_refused_before_anything_runs(tmp_path: Path) -> None:
    path = edited_copy(
        tmp_path, DATA / "myoshirt_bench_short.toml", 'kind = "ramp"', 'kind = "rampp"'
    )
    out = tmp_path / "out"
    with pytest.raises(ProtocolError) as info:
        run_protocol(path, out)
    message = str(info.value)
    assert f"{path}:15: field 'tests[1].exercise.kind'" in message
    assert "'rampp'" in message and "ramp/DF" in message
    assert not out.exists()


def test_a_test_of_another_device_is_refused_at_its_line(tmp_path: Path) -> None:
    # RAUPEX's "active" test means nothing to the Myoshirt's analysis.
    path = edited_copy(
        tmp_path, DATA / "myoshirt_bench_short.toml", 'test = "ramp"', 'test = "active"'
    )
    expected = "expected one of the myoshirt tests ['step', 'ramp', 'sine', 'tracking']"
    assert f"{path}:13: field 'tests[1].test': {expected}" in _load_error(path)


def test_a_bad_variant_is_refused_at_its_own_line(tmp_path: Path) -> None:
    path = edited_copy(
        tmp_path, DATA / "myoshirt_bench_short.toml", 'variant = "testbench"', 'variant = "bench"'
    )
    line = 1 + (DATA / "myoshirt_bench_short.toml").read_text().splitlines().index(
        'variant = "testbench"'
    )
    with pytest.raises(ProtocolError) as info:
        run_protocol(path, tmp_path / "out")
    message = str(info.value)
    assert f"{path}:{line}: field 'protocol.variant'" in message
    assert "variant must be one of ['wearable', 'testbench'], got 'bench'" in message


def test_an_out_of_range_setting_is_refused_before_anything_runs(tmp_path: Path) -> None:
    path = edited_copy(
        tmp_path, DATA / "myoshirt_short.toml", "support_pct = 70", "support_pct = 700"
    )
    out = tmp_path / "out"
    with pytest.raises(ProtocolError, match=r":9: field 'settings.support_pct': .*within"):
        run_protocol(path, out)
    assert not out.exists()


@pytest.mark.parametrize(
    ("setting", "expected"),
    [
        ("if_kp = 99999", r"'settings.if_kp': .*if_kp must be within"),
        ("supprt_pct = 50", r"'settings.supprt_pct': .*unknown parameter 'supprt_pct'"),
    ],
)
def test_every_myoshirt_setting_reaches_the_device(
    tmp_path: Path, setting: str, expected: str
) -> None:
    """A misspelt or out-of-range gain is refused, not run with the default in silence."""
    path = edited_copy(tmp_path, DATA / "myoshirt_short.toml", "support_pct = 70", setting)
    with pytest.raises(ProtocolError, match=rf":9: field {expected}"):
        run_protocol(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_only_matching_no_condition_is_an_error_listing_the_conditions(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(ProtocolError) as info:
        run_protocol(DATA / "myoshirt_bench_short.toml", out, only=["zzz"])
    message = str(info.value)
    assert "no condition id starts with 'zzz'" in message
    assert "'step/DF'" in message and "'sine/IF'" in message
    assert not out.exists()


def test_cli_only_matching_no_condition_exits_nonzero_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "console.cli",
            "run",
            str(DATA / "myoshirt_bench_short.toml"),
            "--only",
            "zzz",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "no condition id starts with 'zzz'" in proc.stderr
    assert not out.exists()


def test_a_crash_inside_a_condition_is_one_line_and_leaves_no_empty_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import protocols.runner
    from console.cli import main

    def crash(*args: object) -> None:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(protocols.runner, "run_condition", crash)
    out = tmp_path / "out"
    argv = ["run", str(DATA / "myoshirt_bench_short.toml"), "--only", "ramp/IF", "--out", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "error: condition 'ramp/IF' failed: ZeroDivisionError: float division by zero" in err
    assert "Traceback" not in err and "--debug" in err
    assert not out.exists(), "nothing was recorded, so no folder is left behind"
    assert main([*argv, "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_a_crash_keeps_what_the_finished_conditions_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import protocols.runner
    from protocols.recording import read_messages
    from protocols.runner import ConditionError

    real = protocols.runner.run_condition

    def crash_on_the_second(protocol, condition, parts_dir):
        if condition.id == "ramp/IF":
            raise ZeroDivisionError("float division by zero")
        return real(protocol, condition, parts_dir)

    monkeypatch.setattr(protocols.runner, "run_condition", crash_on_the_second)
    out = tmp_path / "out"
    with pytest.raises(ConditionError, match="recordings so far in"):
        run_protocol(DATA / "myoshirt_bench_short.toml", out, only=["ramp/DFF", "ramp/IF"])
    (kept,) = sorted((out / "parts").glob("*.mcap"))
    topics = {topic for topic, _ in read_messages(kept)}
    assert topics and all(t.startswith("/") for t in topics), "the finished run is readable"
    assert not (out / "results.json").exists()


def _parallel_run_signalled(
    out: Path, sig: signal.Signals, whole_group: bool, after_parts: int = 3
) -> tuple[subprocess.Popen[str], str, list[psutil.Process]]:
    """``rehab run raupex_active.toml --jobs 2`` (five conditions) in its own process group,
    sent ``sig`` once ``after_parts`` conditions have started: (the ended run, its stderr, the
    processes it had started)."""
    argv = [sys.executable, "-m", "console.cli", "run", "protocols/raupex_active.toml"]
    run = subprocess.Popen(
        [*argv, "--jobs", "2", "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    parts = out / "parts"
    try:
        for _ in range(1200):
            if _all_recording(parts, after_parts):
                break
            time.sleep(0.1)
        children = psutil.Process(run.pid).children()
        if whole_group:
            os.killpg(run.pid, sig)
        else:
            os.kill(run.pid, sig)
        _, errors = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    return run, errors, children


def _all_recording(parts: Path, count: int) -> bool:
    """Whether ``count`` conditions have started and each has recorded a state (flushed within
    1 s), so that a signal lands in a running exercise, not in the few ticks between a
    condition opening its recording and logging its first state."""
    recordings = sorted(parts.glob("*.mcap")) if parts.is_dir() else []
    return len(recordings) >= count and all(
        any(topic == "/state" for topic, _ in read_messages(r)) for r in recordings
    )


def _still_running(
    processes: list[psutil.Process], timeout_s: float = 30.0
) -> list[psutil.Process]:
    """Those of ``processes`` still running after ``timeout_s`` (a zombie has ended)."""
    _, alive = psutil.wait_procs(processes, timeout=timeout_s)
    return [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


def _check_interrupted(out: Path, errors: str) -> None:
    """No traceback, the one-line message, the conditions started so far recorded and each
    recording readable, a condition running at the signal stopped before its exercise's end,
    the last condition never started, no results."""
    assert "Traceback" not in errors, errors
    parts = out / "parts"
    message = "interrupted: no results written; the recordings of the conditions run so far"
    assert f"{message} are in {parts}" in errors
    kept = sorted(parts.glob("*.mcap"))
    assert 3 <= len(kept) < 5, [k.name for k in kept]
    finished = []
    for recording in kept:
        states = [m for topic, m in read_messages(recording) if topic == "/state"]
        assert states, recording.name
        finished.append(states[-1]["exercise_finished"] == 1.0)
    assert not all(finished), "the conditions running at the signal went on to their end"
    assert not (out / "results.json").exists()


def test_ctrl_c_stops_a_parallel_run_and_keeps_what_it_recorded(tmp_path: Path) -> None:
    """Ctrl-C from the terminal (SIGINT to the whole process group): no further condition
    starts, the running ones stop with their recordings readable, a one-line message, status
    130. Before, the conditions the pool had queued still ran and a traceback ended it."""
    out = tmp_path / "out"
    run, errors, _ = _parallel_run_signalled(out, signal.SIGINT, whole_group=True)
    assert run.returncode == 130, errors
    _check_interrupted(out, errors)


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_to_the_run_alone_stops_its_workers_too(
    tmp_path: Path, sig: signal.Signals, status: int
) -> None:
    """A signal to the run's main process only (a job scheduler's SIGTERM, ``kill -INT``):
    the running conditions are interrupted as by Ctrl-C, their recordings stay readable, and
    no worker outlives the run. Before, SIGTERM ended the main process alone and its workers
    waited for work for ever; SIGINT let the running conditions go on to their end."""
    out = tmp_path / "out"
    run, errors, children = _parallel_run_signalled(out, sig, whole_group=False)
    assert run.returncode == status, errors
    _check_interrupted(out, errors)
    assert not _still_running(children), "a worker outlived the run"


def test_the_workers_of_a_killed_run_end_with_it(tmp_path: Path) -> None:
    """SIGKILL (or the OOM killer) to a parallel run: its workers end with it instead of
    waiting for work for ever; what they recorded stays readable."""
    out = tmp_path / "out"
    run, _, children = _parallel_run_signalled(
        out, signal.SIGKILL, whole_group=False, after_parts=2
    )
    assert run.returncode == -signal.SIGKILL
    assert len(children) >= 2
    assert not _still_running(children), "a worker outlived the killed run"
    for recording in sorted((out / "parts").glob("*.mcap")):
        assert any(True for _ in read_messages(recording)), recording.name


def test_an_interrupt_during_a_conditions_set_up_still_closes_its_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C between a condition opening its recording and starting its exercise: the
    recording is finished (summary written), not left open."""
    protocol = load_protocol(ROOT / "protocols" / "raupex_active.toml")
    analysis = analysis_for(protocol.device)

    def interrupted(*_args: object) -> list[dict[str, object]]:
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis, "setup_commands", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_condition(protocol, protocol.conditions[0], tmp_path)
    [recording] = tmp_path.glob("*.mcap")
    with recording.open("rb") as stream:
        assert make_reader(stream).get_summary() is not None


def _tracking_result(controller: str, participant: str, pos_rmse_deg: float) -> SimpleNamespace:
    condition = SimpleNamespace(
        test="tracking", controller=controller, participant=SimpleNamespace(id=participant)
    )
    return SimpleNamespace(condition=condition, metrics={"pos_rmse_deg": pos_rmse_deg})


def test_a_check_compares_two_controllers_over_the_same_participants() -> None:
    """With --only, DF over L02 alone was checked against unpowered over L01 and L02, and the
    check failed where the full run held."""
    results = [
        _tracking_result("DF", "L02", 7.3),
        _tracking_result("unpowered", "L01", 2.0),
        _tracking_result("unpowered", "L02", 7.0),
    ]
    assert paired_medians(results, "DF", "unpowered", "pos_rmse_deg") == (7.3, 7.0)
    assert paired_medians(results, "IF", "unpowered", "pos_rmse_deg") == (None, None)


def test_a_report_names_its_settings_and_a_partial_run(tmp_path: Path) -> None:
    protocol = load_protocol(ROOT / "protocols" / "myoshirt_tracking.toml")
    ran = [SimpleNamespace(condition=c) for c in protocol.conditions[:2]]
    text = "\n".join(report_header(protocol, ran))
    assert "Settings: `support_pct = 70`" in text
    assert f"2 of its {len(protocol.conditions)} conditions ran (`--only`)" in text
    assert protocol.conditions[2].id in text
    full = "\n".join(
        report_header(protocol, [SimpleNamespace(condition=c) for c in protocol.conditions])
    )
    assert "A part of the protocol" not in full


def test_tracking_medians_leave_out_a_participant_without_the_metric() -> None:
    """A participant whose tracking run a trip cut short before a metric could be computed
    is left out of that metric's median over participants. The report failed on such a run
    (None in the median) unless it was the first participant's, whose None hid the others'."""
    rows: list[dict[str, float | None]] = [
        {"pos_rmse_deg": 2.0, "force_rmse_N": None},
        {"pos_rmse_deg": None, "force_rmse_N": 6.0},
        {"pos_rmse_deg": 4.0, "force_rmse_N": 8.0},
    ]
    medians = participant_medians(rows, ("pos_rmse_deg", "force_rmse_N", "pos_sparc"))
    assert medians == {"pos_rmse_deg": 3.0, "force_rmse_N": 7.0, "pos_sparc": None}


# -- end to end -----------------------------------------------------------------------------------------------
def test_results_follow_the_schema(
    bench_run: tuple[Path, dict], tracking_run: tuple[Path, dict]
) -> None:
    for out, document in (bench_run, tracking_run):
        on_disk = json.loads((out / "results.json").read_text())
        assert on_disk == json.loads(json.dumps(document))
        jsonschema.validate(on_disk, RESULTS_SCHEMA)
    ids = [c["id"] for c in tracking_run[1]["conditions"]]
    assert "tracking/IF" in ids and "tracking/DF" in ids, (
        "per-controller cut-offs over all participants"
    )


def test_report_and_plots_are_written(bench_run: tuple[Path, dict]) -> None:
    out, _ = bench_run
    report = (out / "report.md").read_text()
    assert "Table I" in report and "| IF |" in report
    assert "What must hold" in report
    png = out / "testbench_responses.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_recording_holds_every_condition_at_200_hz(bench_run: tuple[Path, dict]) -> None:
    out, _ = bench_run
    counts: dict[str, int] = {}
    for topic, _ in read_messages(out / "recording.mcap"):
        counts[topic] = counts.get(topic, 0) + 1
    ramp = counts["/ramp/IF/state"]
    # Eq. 16 lasts 8 s (+0.5 s run-out): 200 Hz gives about 1700 samples.
    assert 1600 <= ramp <= 1800
    assert counts["/ramp/IF/event"] >= 2
    assert not (out / "parts").exists()


def test_same_seed_same_results(tmp_path: Path) -> None:
    a = run_protocol(DATA / "myoshirt_bench_short.toml", tmp_path / "a", only=["ramp/IF"])
    b = run_protocol(DATA / "myoshirt_bench_short.toml", tmp_path / "b", only=["ramp/IF"])
    assert a == b


# -- the paper's orderings (section 8), on shortened protocols.
def test_testbench_orderings(bench_run: tuple[Path, dict]) -> None:
    _, doc = bench_run
    ramp = {c: _metrics(doc, "ramp", c)["rmse_N"] for c in ("DF", "DFF", "IF")}
    assert ramp["IF"] < ramp["DF"] < ramp["DFF"], ramp
    step = {c: _metrics(doc, "step", c) for c in ("DF", "IF")}
    # Three periods of eq. 15: three rising steps, the first one at the start tick included.
    assert [step[c]["n_steps"] for c in ("DF", "IF")] == [3, 3]
    for key in ("rise_time_s", "settling_time_s"):
        assert step["IF"][key] < step["DF"][key], (key, step)


def test_position_cost_of_force_errors_from_the_papers_medians() -> None:
    # Paper Fig. 5: DF 3.9 deg with 10.4 N against 3.7 deg unpowered; IF below unpowered.
    assert excess_deg_per_newton(3.9, 3.7, 10.4) == pytest.approx(math.sqrt(3.9**2 - 3.7**2) / 10.4)
    assert excess_deg_per_newton(3.4, 3.7, 3.4) == 0.0
    assert excess_deg_per_newton(3.4, None, 3.4) is None
    assert excess_deg_per_newton(3.4, 3.7, 0.0) is None


def test_tracking_report_shows_the_position_cost_of_force_errors(
    tracking_run: tuple[Path, dict],
) -> None:
    out, _ = tracking_run
    report = (out / "report.md").read_text()
    line = next(x for x in report.splitlines() if x.startswith("Position cost of force errors"))
    assert "DF " in line and "IF " in line and "/ 0.119" in line  # the paper's DF value


def test_tracking_orderings(tracking_run: tuple[Path, dict]) -> None:
    _, doc = tracking_run
    force = {
        c: [_metrics(doc, "tracking", c, p)["force_rmse_N"] for p in ("A", "B")]
        for c in ("DF", "IF")
    }
    assert sum(force["IF"]) < 0.7 * sum(force["DF"]), force
    # The inverted +3 dB criterion over participants (paper III-B): IF meets the 0.67 Hz
    # requirement (below +3 dB at 0.3 Hz, crossing between 0.3 and 1 Hz no earlier than
    # 0.67 Hz, or never); DF is past +3 dB already at 0.3 Hz.
    cutoff = {
        c["controller"]: c["metrics"]
        for c in doc["conditions"]
        if c["test"] == "tracking" and c["participant"] is None
    }
    if_cut = cutoff["IF"]
    assert if_cut["cutoff_status"] == "not_reached" or (
        if_cut["cutoff_status"] == "crossed" and if_cut["cutoff_hz"] >= 0.67
    ), if_cut
    assert cutoff["DF"]["cutoff_status"] == "already_past", cutoff["DF"]
    for participant in ("A", "B"):
        unpowered = _metrics(doc, "tracking", "unpowered", participant)
        limit = max(1.5, 0.4 * unpowered["pos_rmse_deg"])
        for controller in ("DF", "IF"):
            powered = _metrics(doc, "tracking", controller, participant)
            gap = powered["pos_rmse_deg"] - unpowered["pos_rmse_deg"]
            assert abs(gap) <= limit, (controller, participant, powered, unpowered)
        assert unpowered["force_rmse_N"] is None
