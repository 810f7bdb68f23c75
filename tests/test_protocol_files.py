"""Malformed protocol files are refused before anything runs, at the line of what is wrong.

Each case starts from a shipped protocol, changes one line and checks the whole message,
``FILE:LINE: field 'dotted.path': what is wrong``; none runs a condition (the refusals come from
``load_protocol`` and the analyses' ``validate`` hooks, before any device is built).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from protocols.runner import check_protocol
from protocols.schema import ProtocolError, load_protocol
from tests.protocol_support import edited_copy

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "protocols"
CABLE4 = SHIPPED / "cable4_cubic.toml"
MYOSHIRT_BENCH = SHIPPED / "myoshirt_testbench.toml"
MYOSHIRT_TRACKING = SHIPPED / "myoshirt_tracking.toml"
RAUPEX_ACTIVE = SHIPPED / "raupex_active.toml"
CABLE4_EXERCISE = "exercise = { segments = "
"""The start of cable4_cubic.toml's exercise line."""


def _edited(tmp_path: Path, source: Path, old: str, new: str) -> tuple[Path, int]:
    """A copy of ``source`` with ``old`` (there once) replaced by ``new``, and the 1-based line
    on which ``new`` starts in the copy."""
    path = edited_copy(tmp_path, source, old, new)
    text = path.read_text(encoding="utf-8")
    return path, text[: text.index(new)].count("\n") + 1


def _refusal(path: Path) -> str:
    """The message a file is refused with, at load or by the check before running."""
    with pytest.raises(ProtocolError) as info:
        check_protocol(load_protocol(path))
    return str(info.value)


def _line_of(path: Path, start: str) -> int:
    """The 1-based line of ``path`` that starts with ``start`` (there once)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    found = [n for n, line in enumerate(lines, 1) if line.startswith(start)]
    assert len(found) == 1, start
    return found[0]


def _rehab_run(path: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "console.cli", "run", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


# -- 1. the cable exoskeleton's exercise values -------------------------------------------------
_CABLE4_REFUSED = "refused by the cable4 device in condition 'cubic/pd_ff': select_exercise: "
_REPS = "repetitions = 3"
_SIGNS = "joint_signs = [1, 1, 1, -1]"
_IN_RANGE = "an integer within 1..100, got"
_SIGNS_ARE = "four values of 1 or -1, got"


@pytest.mark.parametrize(
    ("old", "new", "key", "reason"),
    [
        (_REPS, "repetitions = -1", "repetitions", f"{_IN_RANGE} -1"),
        (_REPS, "repetitions = 1.5", "repetitions", f"{_IN_RANGE} 1.5"),
        (_REPS, 'repetitions = "3"', "repetitions", f"{_IN_RANGE} '3'"),
        (_REPS, "repetitions = 1000", "repetitions", f"{_IN_RANGE} 1000"),
        (_SIGNS, "joint_signs = [1, 1, 2, -1]", "joint_signs", f"{_SIGNS_ARE} [1, 1, 2, -1]"),
        (_SIGNS, "joint_signs = [1, 1]", "joint_signs", f"{_SIGNS_ARE} [1, 1]"),
        (_REPS, f"{_REPS}, stroke_s = nan", "stroke_s", "a number within 0.5..60.0, got nan"),
        (_REPS, f"{_REPS}, stroke_s = -3.0", "stroke_s", "within 0.5..60.0, got -3.0"),
        (_REPS, f"{_REPS}, stroke_s = 1e9", "stroke_s", "within 0.5..60.0, got 1000000000.0"),
    ],
)
def test_a_bad_cable4_exercise_value_is_refused_at_its_field(
    tmp_path: Path, old: str, new: str, key: str, reason: str
) -> None:
    """Refused whatever the segment, these once passed as every segment "refused" and the run
    went on, played nothing and exited 0."""
    path, line = _edited(tmp_path, CABLE4, old, new)
    assert _refusal(path) == (
        f"{path}:{line}: field 'tests[0].exercise.{key}': {_CABLE4_REFUSED}"
        f"exercise.{key} must be {reason}"
    )


def test_an_unknown_cable4_exercise_key_is_refused_at_its_field(tmp_path: Path) -> None:
    path, line = _edited(tmp_path, CABLE4, "repetitions = 3", "repetitions = 3, speed = 3")
    assert _refusal(path) == (
        f"{path}:{line}: field 'tests[0].exercise.speed': {_CABLE4_REFUSED}exercise.speed is "
        "not an exercise field; valid: ['kind', 'segment', 'segments', 'waypoints_deg', "
        "'durations_s', 'repetitions', 'stroke_s', 'joint_signs']"
    )


def test_rehab_run_refuses_a_bad_cable4_exercise_with_exit_code_2(tmp_path: Path) -> None:
    path, line = _edited(tmp_path, CABLE4, "repetitions = 3", "repetitions = -1")
    out = tmp_path / "out"
    proc = _rehab_run(path, out)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"error: {path}:{line}: field 'tests[0].exercise.repetitions': {_CABLE4_REFUSED}"
        "exercise.repetitions must be an integer within 1..100, got -1"
    )
    assert not out.exists()


# -- 2. text that is not UTF-8 ------------------------------------------------------------------
def test_a_byte_that_is_not_utf8_is_refused_with_its_line(tmp_path: Path) -> None:
    text = CABLE4.read_bytes().replace(b'name = "cable4_cubic"', b'name = "cable4_\xffcubic"')
    path = tmp_path / "latin.toml"
    path.write_bytes(text)
    line = _line_of(CABLE4, "name = ")
    assert _refusal(path) == (
        f"{path}: cannot read as UTF-8 text: line {line}, column 16: byte 0xff is not UTF-8 "
        "there (invalid start byte); save the file as UTF-8"
    )


def test_rehab_run_refuses_a_latin1_comment_without_a_traceback(tmp_path: Path) -> None:
    path = tmp_path / "latin.toml"
    path.write_bytes(b"# caf\xe9\n" + CABLE4.read_bytes())
    out = tmp_path / "out"
    proc = _rehab_run(path, out)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"error: {path}: cannot read as UTF-8 text: line 1, column 6: byte 0xe9 is not UTF-8 "
        "there (invalid continuation byte); save the file as UTF-8"
    )
    assert not out.exists()


def test_a_byte_order_mark_at_the_start_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + CABLE4.read_bytes())
    assert load_protocol(path).name == "cable4_cubic"


# -- 3. TOML syntax errors at their line --------------------------------------------------------
_TWICE = "a key (or the first part of a dotted key) given a value twice"


@pytest.mark.parametrize(
    ("new", "below", "message"),
    [
        ("seed = \n", 0, "Invalid value (column 8)"),
        ("seed = 4\nseed = 5\n", 1, f"Cannot overwrite a value (column 9): {_TWICE}"),
        ("seed = 4\n[protocol]\n", 1, "Cannot declare ('protocol',) twice (column 10)"),
    ],
)
def test_a_toml_syntax_error_is_reported_at_its_line_first(
    tmp_path: Path, new: str, below: int, message: str
) -> None:
    """``below``: lines from the edit's first line to the one tomllib names."""
    path, line = _edited(tmp_path, CABLE4, "seed = 4\n", new)
    assert _refusal(path) == f"{path}:{line + below}: not valid TOML: {message}"


# -- 4. participant ids -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("pid", "expected"),
    [
        (
            "mean",
            "a participant id other than 'mean' and 'by_speed' (the last parts of the ids of "
            "results rows over all participants, e.g. 'active/fsm/mean'), got 'mean'",
        ),
        (
            "by_speed",
            "a participant id other than 'mean' and 'by_speed' (the last parts of the ids of "
            "results rows over all participants, e.g. 'active/fsm/mean'), got 'by_speed'",
        ),
        (
            "A/1",
            "a participant id without '/' (it separates the parts of a condition id, "
            "test/controller/participant), got 'A/1'",
        ),
        ("", "a participant id (text of 1..64 characters, not blank), got ''"),
        (" ", "a participant id (text of 1..64 characters, not blank), got ' '"),
    ],
)
def test_a_raupex_participant_id_that_would_break_the_ids_is_refused(
    tmp_path: Path, pid: str, expected: str
) -> None:
    path, line = _edited(tmp_path, RAUPEX_ACTIVE, 'id = "A"\n', f'id = "{pid}"\n')
    assert _refusal(path) == f"{path}:{line}: field 'participants[0].id': expected {expected}"


def test_a_myoshirt_participant_id_mean_is_refused(tmp_path: Path) -> None:
    path, line = _edited(tmp_path, MYOSHIRT_TRACKING, 'id = "P2"', 'id = "mean"')
    assert _refusal(path).startswith(
        f"{path}:{line}: field 'participants[1].id': expected a participant id other than 'mean'"
    )


def test_a_cable4_participant_named_as_a_segment_is_refused(tmp_path: Path) -> None:
    person = '\n[[participants]]\nid = "q1"\nsex = "male"\nheight_m = 1.75\nmass_kg = 75.0\n'
    path = tmp_path / "cable4.toml"
    path.write_text(CABLE4.read_text(encoding="utf-8") + person, encoding="utf-8")
    line = _line_of(path, 'id = "q1"')
    assert _refusal(path) == (
        f"{path}:{line}: field 'participants[0].id': expected a participant id other than the "
        "segments' ['q1', 'q2', 'q3', 'q4'] (a segment's results row is "
        "'<condition id>/<segment>'), got 'q1'"
    )


# -- 5. variants --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("source", "device", "seed"),
    [(RAUPEX_ACTIVE, "raupex", "seed = 11"), (CABLE4, "cable4", "seed = 4")],
)
def test_a_variant_is_refused_on_a_device_without_variants(
    tmp_path: Path, source: Path, device: str, seed: str
) -> None:
    path, line = _edited(tmp_path, source, f"{seed}\n", f'variant = "banana"\n{seed}\n')
    assert _refusal(path) == (
        f"{path}:{line}: field 'protocol.variant': the {device} device has no variants "
        "(remove protocol.variant), got 'banana'"
    )


def test_an_unknown_myoshirt_variant_lists_the_valid_ones(tmp_path: Path) -> None:
    path, line = _edited(tmp_path, MYOSHIRT_BENCH, 'variant = "testbench"', 'variant = "banana"')
    assert _refusal(path) == (
        f"{path}:{line}: field 'protocol.variant': variant must be one of "
        "['wearable', 'testbench'], got 'banana'"
    )


# -- 6. the protocol's name ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["", "   "])
def test_a_blank_protocol_name_is_refused(tmp_path: Path, name: str) -> None:
    path, line = _edited(tmp_path, CABLE4, 'name = "cable4_cubic"', f'name = "{name}"')
    assert _refusal(path) == (
        f"{path}:{line}: field 'protocol.name': expected a name (text that is not blank), "
        f"got {name!r}"
    )


# -- 7. the seed --------------------------------------------------------------------------------
@pytest.mark.parametrize(("seed", "shown"), [("-5", "-5"), ("2.0", "2.0"), ("true", "True")])
def test_a_bad_seed_is_refused_at_its_own_line(tmp_path: Path, seed: str, shown: str) -> None:
    path, line = _edited(tmp_path, MYOSHIRT_TRACKING, "seed = 2\n", f"seed = {seed}\n")
    assert _refusal(path) == (
        f"{path}:{line}: field 'protocol.seed': expected an integer seed >= 0, got {shown}"
    )


# -- 8. counts are integers ---------------------------------------------------------------------
@pytest.mark.parametrize(("periods", "shown"), [("2.5", "2.5"), ("0", "0"), ("true", "True")])
def test_myoshirt_periods_must_be_an_integer(tmp_path: Path, periods: str, shown: str) -> None:
    path, line = _edited(
        tmp_path,
        MYOSHIRT_BENCH,
        'kind = "step", periods = 10',
        f'kind = "step", periods = {periods}',
    )
    assert _refusal(path) == (
        f"{path}:{line}: field 'tests[0].exercise.periods': expected an integer within "
        f"1..100, got {shown}"
    )


@pytest.mark.parametrize(
    ("exercise", "key", "expected"),
    [
        ("{ complexity = 2.0, speed = 1 }", "complexity", "1..5, got 2.0"),
        ("{ complexity = 2, speed = 1.0 }", "speed", "1..3, got 1.0"),
        ('{ name = "Ex_11", repetitions = 2.5 }', "repetitions", "1..100, got 2.5"),
    ],
)
def test_raupex_exercise_levels_and_counts_must_be_integers(
    tmp_path: Path, exercise: str, key: str, expected: str
) -> None:
    path, line = _edited(
        tmp_path,
        RAUPEX_ACTIVE,
        'controllers = ["fsm"]\n',
        f'controllers = ["fsm"]\nexercise = {exercise}\n',
    )
    assert _refusal(path) == (
        f"{path}:{line + 1}: field 'tests[0].exercise.{key}': expected an integer within {expected}"
    )


@pytest.mark.parametrize("repetitions", ["2.5", "1000"])
def test_a_raupex_participants_repetitions_must_be_an_integer_within_range(
    tmp_path: Path, repetitions: str
) -> None:
    path = tmp_path / RAUPEX_ACTIVE.name
    text = RAUPEX_ACTIVE.read_text(encoding="utf-8")
    path.write_text(text.replace("repetitions = 3\n", f"repetitions = {repetitions}\n", 1))
    line = text[: text.index("repetitions = 3\n")].count("\n") + 1
    assert _refusal(path) == (
        f"{path}:{line}: field 'participants[0].repetitions': expected an integer within "
        f"1..100, got {float(repetitions) if '.' in repetitions else int(repetitions)}"
    )


def test_participants_whose_ids_differ_only_in_unsafe_characters_record_apart() -> None:
    """A condition's recording part is named after its id; "P 1" and "P_1" used to write one
    file, the second condition's over the first's."""
    from protocols.runner import _safe_name

    names = {_safe_name(f"tracking/DF/{pid}") for pid in ("P 1", "P_1", "P-1", "P.1")}
    assert len(names) == 4
    assert _safe_name("ramp/IF") == "ramp_IF"
    assert _safe_name("tracking/DF/P 1").startswith("tracking_DF_P_1-")
