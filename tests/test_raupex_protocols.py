"""RAUPEX protocols: the shipped files match Tables 4-5; a shortened run end to end and its orderings."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from protocols.analysis import analysis_for
from protocols.runner import run_protocol
from protocols.schema import ProtocolError, load_protocol
from sim.control.raupex_exercises import DEFAULT_EXERCISE_FILE
from sim.devices.raupex import Raupex
from tests.protocol_support import edited_copy

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
RESULTS_SCHEMA = json.loads((ROOT / "protocols" / "results.schema.json").read_text())
METRICS = (
    "AE_1",
    "AE_2",
    "IF_1",
    "IF_2",
    "peak_interaction_upper_N",
    "peak_interaction_lower_N",
    "max_tracking_error_deg",
    "overshoot_pct",
)
# Table 4 / 5: operator -> (sex, mass [kg], height [m], l1 [m], l2 [m]).
OPERATORS = {
    "A": ("male", 72.0, 1.70, 0.292, 0.240),
    "B": ("female", 62.0, 1.61, 0.272, 0.220),
    "C": ("male", 68.5, 1.66, 0.285, 0.231),
    "D": ("male", 74.0, 1.72, 0.308, 0.255),
}
TABLE_4_EXERCISES = {
    "A": ("Ex_32", "Ex_22", "Ex_13"),
    "B": ("Ex_12", "Ex_31", "Ex_41"),
    "C": ("Ex_23", "Ex_41", "Ex_33"),
    "D": ("Ex_41", "Ex_53", "Ex_22"),
}


@pytest.fixture(scope="module")
def active_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("raupex_active")
    return out, run_protocol(DATA / "raupex_active_short.toml", out)


@pytest.fixture(scope="module")
def passive_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("raupex_passive")
    return out, run_protocol(DATA / "raupex_passive_short.toml", out, jobs=2)


def _condition(document: dict, cid: str) -> dict:
    return next(c for c in document["conditions"] if c["id"] == cid)


# -- shipped protocol files ---------------------------------------------------------------------
def _profiles(protocol) -> dict:
    return {c.participant.id: c.participant for c in protocol.conditions if c.participant}


def test_active_protocol_is_table_4() -> None:
    protocol = load_protocol(ROOT / "protocols" / "raupex_active.toml")
    people = _profiles(protocol)
    assert {c.test for c in protocol.conditions} == {"active"}
    assert {c.controller for c in protocol.conditions} == {"fsm"}
    for pid, (sex, mass, height, l1, l2) in OPERATORS.items():
        p = people[pid]
        assert (p.profile.sex, p.profile.mass_kg, p.profile.height_m) == (sex, mass, height)
        assert (p.profile.upper_arm_m, p.profile.forearm_m) == (l1, l2)
        assert p.exercises == TABLE_4_EXERCISES[pid] and p.repetitions == 3
        assert p.profile.impairment == 1.0  # complete motor injury: the FSM carries the arm
    assert people["A-speed"].exercises == ("Ex_31", "Ex_32", "Ex_33")


def test_passive_protocol_is_table_5() -> None:
    protocol = load_protocol(ROOT / "protocols" / "raupex_passive.toml")
    people = _profiles(protocol)
    assert set(people) == set(OPERATORS)
    for pid, (sex, mass, height, l1, l2) in OPERATORS.items():
        p = people[pid].profile
        assert (p.sex, p.mass_kg, p.height_m, p.upper_arm_m, p.forearm_m) == (
            sex,
            mass,
            height,
            l1,
            l2,
        )
        assert 0.0 < p.impairment < 1.0  # incomplete: some voluntary torque
        assert people[pid].repetitions == 6
    passive = [c for c in protocol.conditions if c.test == "passive"]
    assert len(passive) == 4 and {c.controller for c in passive} == {"impedance"}
    assert all(c.exercise == {"kind": "random"} for c in passive)


# -- bad files: refused before anything runs -------------------------------------------------------
def _refusal(path: Path, out: Path) -> str:
    """The ProtocolError of running ``path``; nothing may have been written."""
    with pytest.raises(ProtocolError) as info:
        run_protocol(path, out, jobs=2)
    assert not out.exists()
    return str(info.value)


def test_an_unknown_exercise_in_a_participants_list_is_refused_before_anything_runs(
    tmp_path: Path,
) -> None:
    path = edited_copy(
        tmp_path,
        ROOT / "protocols" / "raupex_active.toml",
        'exercises = ["Ex_32", "Ex_22", "Ex_13"]',
        'exercises = ["Ex_32", "Ex_22", "Ex_77"]',
    )
    message = _refusal(path, tmp_path / "out")
    assert f"{path}:31: field 'participants[0].exercises[2]'" in message
    assert "'Ex_77'" in message and "'Ex_11'" in message and "'Ex_53'" in message


def test_a_number_in_a_participants_exercises_is_refused_as_a_wrong_type(tmp_path: Path) -> None:
    path = edited_copy(tmp_path, DATA / "raupex_active_short.toml", '"Ex_13"]', "13]")
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    assert (
        f"{path}:20: field 'participants[0].exercises[2]': expected an exercise name (text), got 13"
        in str(info.value)
    )


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        (
            'name = "Ex_31"',
            'name = "Ex_99"',
            ":25: field 'tests[1].exercise.name': refused by the raupex device",
        ),
        (
            'exercise = { kind = "random" }',
            'exercise = { kind = "random", rest_s = -1 }',
            ":20: field 'tests[0].exercise.rest_s'",
        ),
        (
            'repetitions = 6\n\n[[participants]]\nid = "B"',
            'repetitions = 600\n\n[[participants]]\nid = "B"',
            ":35: field 'participants[0].repetitions'",
        ),
        (
            '[[tests]]\ntest = "passive"',
            '[settings]\nmode_threshold_n = -1.0\n\n[[tests]]\ntest = "passive"',
            ":18: field 'settings.mode_threshold_n'",
        ),
        (
            '[[tests]]\ntest = "active"',
            '[[tests]]\ntest = "ramp"',
            ":23: field 'tests[1].test': expected one of the raupex tests ['active', 'passive']",
        ),
        (
            'exercise = { name = "Ex_31", repetitions = 3, relaxed = true }',
            "exercise = { repetitions = 3, relaxed = true }",
            ":25: field 'tests[1].exercise': active/fsm/A: an active test needs an exercise: "
            'exercise.name (e.g. "Ex_31")',
        ),
        (  # a misspelt "name" is named, not reported as no exercise
            'exercise = { name = "Ex_31", repetitions = 3, relaxed = true }',
            'exercise = { nmae = "Ex_31", repetitions = 3, relaxed = true }',
            ":25: field 'tests[1].exercise.nmae': refused by the raupex device",
        ),
        (  # the impedance mode ran the active test and scored it against Table 4
            'controllers = ["fsm"]',
            'controllers = ["impedance"]',
            ":24: field 'tests[1].controllers': expected the controller of the active test, "
            "['fsm'], got 'impedance'",
        ),
        (  # a list the named exercise would have replaced in silence
            'repetitions = 6\n\n[[participants]]\nid = "B"',
            'repetitions = 6\nexercises = ["Ex_11"]\n\n[[participants]]\nid = "B"',
            ":36: field 'participants[0].exercises': expected no exercises list here: no test "
            "reads it",
        ),
    ],
    ids=[
        "exercise_name",
        "exercise_value",
        "participant_repetitions",
        "setting",
        "test",
        "no_exercise",
        "misspelt_name",
        "controller_of_another_test",
        "participant_exercises_unread",
    ],
)
def test_a_bad_exercise_or_setting_is_refused_at_its_field_before_anything_runs(
    tmp_path: Path, old: str, new: str, fragment: str
) -> None:
    path = edited_copy(tmp_path, ROOT / "protocols" / "raupex_passive.toml", old, new)
    assert fragment in _refusal(path, tmp_path / "out")


# -- end to end ----------------------------------------------------------------------------------
def test_results_report_and_recording(
    active_run: tuple[Path, dict], passive_run: tuple[Path, dict]
) -> None:
    for out, document in (active_run, passive_run):
        on_disk = json.loads((out / "results.json").read_text())
        assert on_disk == json.loads(json.dumps(document))
        jsonschema.validate(on_disk, RESULTS_SCHEMA)
        report = (out / "report.md").read_text()
        assert "What must hold" in report and "Where and why" in report
        assert (out / "recording.mcap").stat().st_size > 0
    active = _condition(active_run[1], "active/fsm/A")
    assert (active["test"], active["controller"], active["participant"]) == ("active", "fsm", "A")
    passive = _condition(passive_run[1], "passive/impedance/B")
    assert (passive["test"], passive["controller"]) == ("passive", "impedance")
    for metrics in (active["metrics"], passive["metrics"]):
        for key in METRICS:
            assert isinstance(metrics[key], float), key
        assert metrics["completed"] and "safety_trip" not in metrics
    assert [row["exercise"] for row in active["metrics"]["exercises"]] == [
        "Ex_11",
        "Ex_12",
        "Ex_13",
    ]
    assert (active_run[0] / "active_mode.png").read_bytes()[:4] == b"\x89PNG"
    assert (passive_run[0] / "passive_mode.png").read_bytes()[:4] == b"\x89PNG"
    # The paper's values stand beside the simulated ones (Table 4: A, Ex_13; Table 5: B).
    active_rows = _report_rows(active_run[0], "| A | Ex_13 |")
    assert len(active_rows) == 1
    for paper in ("/ 0.0235 |", "/ 6.94 |", "/ 0.0458 |", "/ 3.02 |"):
        assert paper in active_rows[0], paper
    passive_rows = _report_rows(passive_run[0], "| B | 0.")
    assert len(passive_rows) == 1
    for paper in ("/ 5.67 |", "/ 9.24 |", "/ 4.51 |", "/ 8.92 |"):
        assert paper in passive_rows[0], paper


def _report_rows(out: Path, start: str) -> list[str]:
    return [line for line in (out / "report.md").read_text().splitlines() if line.startswith(start)]


def test_physical_plausibility(
    active_run: tuple[Path, dict], passive_run: tuple[Path, dict]
) -> None:
    active = _condition(active_run[1], "active/fsm/A")["metrics"]
    passive = _condition(passive_run[1], "passive/impedance/B")["metrics"]
    for m in (active, passive):
        assert 0.0 < m["AE_1"] < 0.05 and 0.0 < m["AE_2"] < 0.1
        assert m["max_tracking_error_deg"] < 10.0  # the safety interrupt never fired
        assert 0.5 < m["peak_interaction_upper_N"] < 40.0
    assert active["overshoot_pct"] < 20.0


# -- the paper's orderings (sec. 4.2-4.3), on the shortened protocols -----------------------------
def test_ae_grows_with_the_speed_level(active_run: tuple[Path, dict]) -> None:
    rows = _condition(active_run[1], "active/fsm/A")["metrics"]["exercises"]
    assert [r["speed_level"] for r in rows] == [1, 2, 3]
    for key in ("AE_1", "AE_2"):
        values = [r[key] for r in rows]
        assert values[0] < values[1] < values[2], (key, values)
    assert "does NOT hold" not in _check_rows(active_run[0], "grows with speed")


def test_rows_state_the_set_point_speed_each_level_delivered(
    active_run: tuple[Path, dict],
) -> None:
    rows = _condition(active_run[1], "active/fsm/A")["metrics"]["exercises"]
    reached = [r["peak_setpoint_speed_deg_s"] for r in rows]
    levels = [r["speed_level_deg_s"] for r in rows]
    assert levels == pytest.approx([45.0, 112.5, 270.0])
    # Levels 1 and 2 reach their speed on Ex_1's longer moves; the 600 deg/s^2 ramp keeps
    # level 3 well short of 270 deg/s on moves of 30 deg (sqrt(600 * 30) = 134 deg/s; the
    # first move starts from the arm's sag, a degree or two below zero, so a little more).
    assert reached[0] == pytest.approx(45.0, rel=0.01)
    assert reached[1] == pytest.approx(112.5, rel=0.01)
    assert 134.0 <= reached[2] <= 140.0
    report = (active_run[0] / "report.md").read_text()
    assert "set-point speed reached / level" in report
    assert "0 reach level 3" in report  # derived from the shipped library, not written by hand


def test_interaction_force_peaks_at_state_transitions(active_run: tuple[Path, dict]) -> None:
    metrics = _condition(active_run[1], "active/fsm/A")["metrics"]
    assert metrics["transition_peak_ratio_upper"] > 1.0
    assert metrics["transition_peak_ratio_lower"] > 1.0


def test_passive_elbow_ae_well_below_active(passive_run: tuple[Path, dict]) -> None:
    passive = _condition(passive_run[1], "passive/impedance/B")["metrics"]
    active = _condition(passive_run[1], "active/fsm/B")["metrics"]
    assert passive["AE_2"] < 0.5 * active["AE_2"]
    # The shoulder check is reported either way, with its evidence.
    assert "passive-mode AE_1" in _check_rows(passive_run[0], "AE_1")


def _check_rows(out: Path, fragment: str) -> str:
    report = (out / "report.md").read_text()
    section = report.split("## What must hold", 1)[1]
    return "\n".join(line for line in section.splitlines() if fragment in line)


def test_the_largest_force_outside_the_windows_is_timed_from_the_last_window() -> None:
    from protocols.raupex_analysis import LOG_HZ, _outside_peak_gap_s

    windows = np.zeros(400, dtype=bool)
    windows[100:140] = True  # one transition window
    force = np.zeros(400)
    force[120] = 5.0  # its own peak
    force[150] = -8.0  # a transient ringing on 10 samples after the window's end
    force[300] = 3.0  # a smaller cruise force
    assert _outside_peak_gap_s(force, windows) == pytest.approx(11 / LOG_HZ)
    force[300] = 9.0  # a cruise force larger than the transient
    assert _outside_peak_gap_s(force, windows) == pytest.approx(161 / LOG_HZ)
    force[20] = 12.0  # before any window: no transient to blame
    assert _outside_peak_gap_s(force, windows) is None
    assert _outside_peak_gap_s(force, np.zeros(400, dtype=bool)) is None


def test_ae_splits_into_the_arms_static_sag_and_what_movement_adds(
    active_run: tuple[Path, dict], passive_run: tuple[Path, dict]
) -> None:
    rows = _condition(active_run[1], "active/fsm/A")["metrics"]["exercises"]
    passive = _condition(passive_run[1], "passive/impedance/B")["metrics"]
    for metrics in [*rows, passive]:
        for k in (1, 2):
            parts = [metrics[f"AE_{k}_{part}"] for part in ("static", "beyond_static", "cross")]
            assert sum(parts) == pytest.approx(metrics[f"AE_{k}"], rel=1e-9), (k, metrics)
    for row in rows:
        # A relaxed arm: its sag in the cuffs is of the size of the whole shoulder error.
        assert 0.5 < row["AE_1_static"] / row["AE_1"] < 2.0, row
        # The robot leads: braking at the raised end of a move lifts the arm out of its sag.
        assert row["AE_1_cross"] < 0.0, row
    # The arm leads: where it decelerates at a peak the robot overshoots, the sag deepens.
    assert passive["AE_1_cross"] > 0.0
    for key in ("AE_1_beyond_static", "AE_2_beyond_static"):
        # What movement adds beyond the sag grows with the speed level (sec. 4.2's reading).
        values = [row[key] for row in rows]
        assert values[0] < values[1] < values[2], (key, values)
    # In passive mode the impedance law drags the robot through a deviation: more than the sag.
    assert passive["AE_1"] > passive["AE_1_static"] > 0.0
    assert "static sag alone: passive" in _check_rows(passive_run[0], "passive-mode AE_1")
    assert "cross term: passive" in _check_rows(passive_run[0], "passive-mode AE_1")


def test_interaction_torques_are_set_against_the_arms_moments(
    active_run: tuple[Path, dict], passive_run: tuple[Path, dict]
) -> None:
    # Sec. 4.2 / 4.3: the equivalent interaction torques as a share of the arm's moments.
    active = _condition(active_run[1], "active/fsm/A")["metrics"]
    passive = _condition(passive_run[1], "passive/impedance/B")["metrics"]
    for m in (active, passive, *active["exercises"]):
        for k in (1, 2):
            share = m[f"interaction_torque_share_{k}"]
            peak, arm = m[f"peak_interaction_torque_{k}_Nm"], m[f"peak_arm_moment_{k}_Nm"]
            assert share == pytest.approx(peak / arm)
            # The arm's weight alone asks for several N m at the shoulder, about 1 at the elbow.
            assert arm > (3.0 if k == 1 else 0.5), (k, m)
    for k in (1, 2):
        # Relaxed and carried, the arm loads the cuffs with what the load model leaves: a part.
        assert 0.0 < active[f"interaction_torque_share_{k}"] < 0.5
        # Moving on their own, the wearer pushes the robot along: the impedance law passes on
        # only (1 - k_p) of the push, so the wearer's effort is a larger share (docs/metrics.md).
        assert passive[f"interaction_torque_share_{k}"] > active[f"interaction_torque_share_{k}"]
    section = (passive_run[0] / "report.md").read_text().split("## Interaction torques")[1]
    assert "| passive | B |" in section and "15-18 %" in section


def test_the_outside_peak_text_says_when_a_trip_cut_the_run_short() -> None:
    from types import SimpleNamespace

    from protocols.raupex_analysis import _outside_peak_text

    def result(metrics: dict) -> SimpleNamespace:
        return SimpleNamespace(condition=SimpleNamespace(id="active/fsm/D"), metrics=metrics)

    below = {"transition_peak_ratio_upper": 0.72, "transition_outside_peak_gap_upper_s": 0.075}
    tripped = {**below, "completed": False, "duration_s": 4.355, "safety_trip": "elbow error"}
    text = _outside_peak_text([result(tripped)], "upper")
    assert "D: the largest force outside comes 0.07 s after" in text
    assert "ended 4.36 s in with a safety trip (elbow error)" in text
    assert "the return to zero among them" in text
    assert "safety trip" not in _outside_peak_text([result({**below, "completed": True})], "upper")


# -- a lab's own exercise library ---------------------------------------------------------------
def _library_protocol(tmp_path: Path, library: str) -> Path:
    path = tmp_path / "lab.toml"
    path.write_text(
        f'[protocol]\nname = "lab"\ndevice = "raupex"\nexercise_library = "{library}"\n\n'
        '[[tests]]\ntest = "active"\ncontrollers = ["fsm"]\n'
        'exercise = { name = "Ex_21", repetitions = 1 }\n\n'
        '[[participants]]\nid = "S01"\nsex = "male"\nheight_m = 1.7\nmass_kg = 70.0\n'
    )
    return path


def test_a_protocol_plays_the_labs_own_exercise_library(tmp_path: Path) -> None:
    """The library is data a lab may replace; a protocol names its file beside it."""
    shipped = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    old = 'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 90.0'
    assert old in shipped
    (tmp_path / "ours.toml").write_text(
        shipped.replace(old, 'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 110.0', 1)
    )
    protocol = load_protocol(_library_protocol(tmp_path, "ours.toml"))
    assert protocol.exercise_library == tmp_path / "ours.toml"
    device = analysis_for("raupex").build_device(protocol, protocol.conditions[0])
    assert isinstance(device, Raupex)
    targets = [s.target_deg for s in device.library.get(2, 1).states]
    assert (75.0, 110.0) in [tuple(round(v, 6) for v in t) for t in targets]


def test_the_report_names_the_library_whose_acceleration_limit_it_quotes(tmp_path: Path) -> None:
    """The speed-levels line quoted a lab's acceleration limit as the shipped file's."""
    from protocols.raupex_analysis import _speed_levels_text

    ours = tmp_path / "ours.toml"
    ours.write_text(DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8"))
    assert f"deg/s^2, {ours})" in _speed_levels_text(ours)
    assert "deg/s^2, assets/raupex/exercises.toml)" in _speed_levels_text(DEFAULT_EXERCISE_FILE)


@pytest.mark.parametrize(
    ("library", "fragment"),
    [
        ("missing.toml", "cannot read exercise file"),
        ("near_the_stop.toml", "field 'shoulder_deg': expected a number within -25..130 deg"),
    ],
)
def test_a_bad_exercise_library_is_refused_at_its_line_before_anything_runs(
    tmp_path: Path, library: str, fragment: str
) -> None:
    shipped = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    (tmp_path / "near_the_stop.toml").write_text(
        shipped.replace(
            'name = "forearm_up"\nshoulder_deg = 75.0',
            'name = "forearm_up"\nshoulder_deg = 134.0',
            1,
        )
    )
    path = _library_protocol(tmp_path, library)
    message = _refusal(path, tmp_path / "out")
    assert f"{path}:4: field 'protocol.exercise_library': {tmp_path / library}" in message
    assert fragment in message


def test_a_bad_exercise_library_names_its_own_line_in_the_run_refusal(tmp_path: Path) -> None:
    """The protocol's line says which setting holds the library; the library's own error, after
    it, says where in that file to look: a state's unknown key deep in the file here."""
    shipped = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    old = 'name = "hand_to_shoulder"\n'
    assert shipped.count(old) == 1
    ours = shipped.replace(old, old + "hold_sec = 0.5\n")
    (tmp_path / "ours.toml").write_text(ours)
    line = ours[: ours.index("hold_sec = 0.5")].count("\n") + 1
    path = _library_protocol(tmp_path, "ours.toml")
    message = _refusal(path, tmp_path / "out")
    assert message.startswith(
        f"{path}:4: field 'protocol.exercise_library': {tmp_path / 'ours.toml'}:{line}: "
        "exercise Ex_5j (complexity 5), state 9: field 'hold_sec': unknown field "
        "(did you mean 'hold_s'?)"
    ), message


def test_an_exercise_library_on_another_device_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(
        '[protocol]\nname = "x"\ndevice = "cable4"\nexercise_library = "ex.toml"\n'
        '[[tests]]\ntest = "cubic"\ncontrollers = ["pd_ff"]\n'
    )
    with pytest.raises(ProtocolError, match=r":4: field 'protocol.exercise_library'"):
        load_protocol(path)
