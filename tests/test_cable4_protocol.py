"""The cable4 cubic-trajectory protocol (paper 002 sec. IV-B): file, runner, results, report."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import jsonschema
import pytest

from protocols.recording import read_messages
from protocols.runner import run_protocol
from protocols.schema import ProtocolError, load_protocol
from sim.control.cable4_trajectory import PAPER_SEGMENTS
from tests.protocol_support import edited_copy

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
RESULTS_SCHEMA = json.loads((ROOT / "protocols" / "results.schema.json").read_text())
METRICS = (
    "rmse_q1_deg",
    "rmse_q2_deg",
    "rmse_q3_deg",
    "rmse_q4_deg",
    "max_tension_N",
    "min_tension_N",
    "tension_violations",
    "qp_solve_p99_us",
)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("cable4")
    return out, run_protocol(DATA / "cable4_short.toml", out)


def _row(document: dict, condition_id: str) -> dict:
    return next(c for c in document["conditions"] if c["id"] == condition_id)["metrics"]


def test_shipped_protocol_is_the_papers_experiment() -> None:
    protocol = load_protocol(ROOT / "protocols" / "cable4_cubic.toml")
    (condition,) = protocol.conditions
    assert (condition.test, condition.controller, condition.participant) == ("cubic", "pd_ff", None)
    assert condition.exercise["segments"] == ["q1", "q2", "q3", "q4"]
    assert condition.exercise["repetitions"] >= 2, "the paper repeats the segments"
    assert condition.exercise["joint_signs"] == [1, 1, 1, -1]
    printed = [(s.start_deg, s.end_deg) for s in PAPER_SEGMENTS]
    assert printed == [(0.0, -28.0), (0.0, -43.0), (24.0, -23.0), (0.0, -38.0)]


def test_results_have_a_row_per_segment_and_follow_the_schema(short_run: tuple[Path, dict]) -> None:
    out, document = short_run
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(document))
    jsonschema.validate(on_disk, RESULTS_SCHEMA)
    ids = [c["id"] for c in document["conditions"]]
    assert ids == ["cubic/pd_ff", "cubic/pd_ff/q1", "cubic/pd_ff/q3", "cubic/pd_ff/q4"]
    assert all((c["test"], c["controller"]) == ("cubic", "pd_ff") for c in document["conditions"])
    for segment in ("q1", "q4"):
        m = _row(document, f"cubic/pd_ff/{segment}")
        assert all(m[key] is not None for key in METRICS)
        assert m["tension_violations"] == 0
        # Measured: the load-cell noise dips below the 2 N floor, never near 60 N.
        assert m["min_tension_N"] > 2.0 - 3.0 and m["max_tension_N"] <= 60.0
        assert m["qp_solve_p99_us"] > 0.0
    q1 = _row(document, "cubic/pd_ff/q1")
    assert q1["rmse_q1_deg"] < 0.1 * 28.0, "tracking close to the plan"
    q4 = _row(document, "cubic/pd_ff/q4")
    assert q4["played_deg"] == [0.0, 38.0] and q4["printed_deg"] == [0.0, -38.0]
    assert "Table II range [0.0, 70.0]" in q4["refused_as_printed"]


def test_a_refused_segment_is_reported_not_played(short_run: tuple[Path, dict]) -> None:
    _, document = short_run
    q3 = _row(document, "cubic/pd_ff/q3")
    assert all(q3[key] is None for key in METRICS)
    assert "refused before motion" in q3["refused"] and "q3" in q3["refused"]
    assert "[0.0, 45.0] deg" in q3["refused"]
    whole = _row(document, "cubic/pd_ff")
    assert whole["segments_played"] == ["q1", "q4"]
    assert set(whole["segments_refused"]) == {"q3"}


def test_report_plots_and_recording(short_run: tuple[Path, dict]) -> None:
    out, _ = short_run
    report = (out / "report.md").read_text()
    assert "## What must hold" in report and "does NOT hold" not in report
    for check in ("tracking close to the plan", "within 2-60 N", "sensor noise visible"):
        assert check in report
    for name in ("cubic_pd_ff_fig6_joints.png", "cubic_pd_ff_fig7_tensions.png"):
        assert (out / name).stat().st_size > 10_000
    states = [t for t, _ in read_messages(out / "recording.mcap") if t.endswith("/state")]
    assert len(states) > 0.9 * 200 * 4.5  # 200 Hz over the 4.5 s exercise


def test_a_condition_whose_only_segment_is_refused_does_not_crash(tmp_path: Path) -> None:
    document = run_protocol(DATA / "cable4_refused.toml", tmp_path)
    (row,) = document["conditions"]
    assert row["metrics"]["rmse_q3_deg"] is None
    assert "Table II" in row["metrics"]["refused"]
    assert "No motion was played" in (tmp_path / "report.md").read_text()


def test_a_tripped_run_reports_partial_metrics(tmp_path: Path) -> None:
    document = run_protocol(DATA / "cable4_trip.toml", tmp_path)
    (row,) = document["conditions"]
    m = row["metrics"]
    assert "tension of cable" in m["safety_trip"]
    assert re.search(r"beyond limit 12\.0+ N", m["safety_trip"])
    assert m["error"] == "not completed before the safety trip"
    assert m["rmse_q1_deg"] is None or math.isfinite(m["rmse_q1_deg"])


@pytest.mark.parametrize(
    ("segments", "fragment"),
    [
        ('["q1", "q5"]', "expected segments from ['q1', 'q2', 'q3', 'q4'], got 'q5'"),
        ('["Q1"]', "got 'Q1'"),
        ('["q1", "q1"]', "expected each segment once, got 'q1' more than once"),
    ],
    ids=["unknown", "capitalised", "repeated"],
)
def test_a_misnamed_or_repeated_segment_is_refused_at_its_field_before_anything_runs(
    tmp_path: Path, segments: str, fragment: str
) -> None:
    """A misspelt segment passed as a refused one and crashed the run after it had started; a
    repeated one gave one row for two plays."""
    path = edited_copy(tmp_path, DATA / "cable4_short.toml", '["q1", "q3", "q4"]', segments)
    out = tmp_path / "out"
    with pytest.raises(ProtocolError) as info:
        run_protocol(path, out)
    line = next(
        n for n, t in enumerate(path.read_text().splitlines(), 1) if t.startswith("exercise")
    )
    message = str(info.value)
    assert f"{path}:{line}: field 'tests[0].exercise.segments': expected" in message
    assert fragment in message
    assert not out.exists()


def test_a_left_arm_is_refused_at_the_participants_side(tmp_path: Path) -> None:
    participant = '\n[[participants]]\nid = "L"\nsex = "male"\nheight_m = 1.7\nmass_kg = 70.0\n'
    path = tmp_path / "left.toml"
    path.write_text((DATA / "cable4_short.toml").read_text() + participant + 'side = "left"\n')
    with pytest.raises(ProtocolError) as info:
        run_protocol(path, tmp_path / "out")
    lines = path.read_text().splitlines()
    line = next(n for n, text in enumerate(lines, 1) if text.startswith("side"))
    assert f"{path}:{line}: field 'participants[0].side'" in str(info.value)
    assert "built for the right arm" in str(info.value)
