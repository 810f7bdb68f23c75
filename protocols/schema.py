"""Protocol files: TOML, schema-checked, expanded into independent conditions.

A protocol names a device, its tests and (for worn devices) its participants; every
(test, controller, participant) is one condition, run on its own engine with its own seed.
A bad file raises ProtocolError naming the file, the line, the field and what was expected: an
unknown key at its own line (with the closest known key), a missing key at its table's header
(:func:`sim.toml_location.line_of`, which finds the lines of exercise libraries too).
The checks here are the device-agnostic ones; what a device would refuse (exercise names, values)
is checked before any condition runs by ``protocols.runner.check_protocol``, which reports it
through :func:`protocol_error` at the field's line.

Layout (docs/protocols.md)::

    [protocol]
    name = "myoshirt_testbench"
    device = "myoshirt"
    variant = "testbench"            # device-specific, optional
    seed = 1
    exercise_library = "ex.toml"     # RAUPEX only, optional: a library of the lab's own
    description = "..."

    [settings]                       # optional analysis and device settings
    support_pct = 70

    [[tests]]
    test = "ramp"                    # step | ramp | sine | tracking | active | passive | cubic
    controllers = ["DF", "DFF", "IF"]
    exercise = { kind = "ramp" }

    [[participants]]                 # optional; omitted on a testbench
    id = "P1"
    sex = "female"
    height_m = 1.60
    mass_kg = 53.0
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sim.patient import PatientError, PatientProfile
from sim.toml_location import line_of, syntax_error_at, undecodable_at

DEVICE_TESTS = {
    "myoshirt": ("step", "ramp", "sine", "tracking"),
    "raupex": ("active", "passive"),
    "cable4": ("cubic",),
}
"""The tests each device's analysis knows (its paper's experiments)."""
TESTS = tuple(t for tests in DEVICE_TESTS.values() for t in tests)
DEVICE_CONTROLLERS = {
    "myoshirt": ("DF", "DFF", "IF", "unpowered"),
    "raupex": ("fsm", "impedance"),
    "cable4": ("pd_ff",),
}

TEST_CONTROLLERS = {
    ("raupex", "active"): ("fsm",),
    ("raupex", "passive"): ("impedance",),
}
"""Tests that only one of the device's controllers can run: RAUPEX's active test is the state
machine's (Table 4), the passive test the impedance mode's (Table 5). Elsewhere every
controller of the device may run every test."""
EXERCISE_LIBRARY_DEVICES = ("raupex",)
"""Devices whose exercises are a library file a protocol may replace (``exercise_library``)."""
WORN_TESTS = {("myoshirt", "tracking")}
"""Tests of a device worn by a person, which need ``[[participants]]``: the movement-tracking
analysis is per participant (paper 000, II-F)."""


class ProtocolError(ValueError):
    """A protocol file that cannot be run; the message names file, line and field."""


@dataclass(frozen=True)
class Participant:
    """A simulated participant: an id and the wearer profile."""

    id: str
    profile: PatientProfile
    repetitions: int = 1
    exercises: tuple[str, ...] = ()


@dataclass(frozen=True)
class Condition:
    """One independent run.

    Attributes:
        id: unique within the protocol, e.g. "ramp/IF" or "tracking/DF/P3".
        test: one of TESTS.
        controller: the device mode that runs.
        participant: who wears the device (None on a testbench).
        exercise: the device exercise (passed to select_exercise).
        seed: the condition's seed, derived from the protocol seed and its index.
        repetitions: the participant's repetitions (1 on a testbench).
        test_index: index of the ``[[tests]]`` table it comes from (for error locations).
    """

    id: str
    test: str
    controller: str
    participant: Participant | None
    exercise: Mapping[str, Any]
    seed: int
    repetitions: int = 1
    test_index: int = 0


@dataclass(frozen=True)
class Protocol:
    """A parsed protocol file.

    ``participants`` are the ``[[participants]]`` tables in file order; ``source`` is the file's
    text, kept so that checks after parsing (a device's) can name the line of a field.
    """

    path: Path
    name: str
    device: str
    variant: str | None
    seed: int
    description: str
    settings: Mapping[str, Any]
    conditions: tuple[Condition, ...] = field(default_factory=tuple)
    participants: tuple[Participant, ...] = field(default_factory=tuple)
    source: str = field(default="", repr=False, compare=False)
    exercise_library: Path | None = None
    """An exercise library file of the lab's own (RAUPEX), relative paths resolved against the
    protocol file's folder; None plays the device's shipped library."""


def _dotted(where: tuple[str | int, ...]) -> str:
    """``("participants", 0, "id")`` as ``participants[0].id``."""
    return "".join(
        f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(where)
    )


def field_error(path: Path, text: str, where: tuple[str | int, ...], message: str) -> ProtocolError:
    """``FILE:LINE: field 'WHERE': MESSAGE`` (the line of the field, or of its table)."""
    line = line_of(text, where)
    at = f"{path}:{line}" if line else str(path)
    return ProtocolError(f"{at}: field '{_dotted(where)}': {message}")


def protocol_error(protocol: Protocol, where: tuple[str | int, ...], message: str) -> ProtocolError:
    """A ProtocolError at a field of a parsed protocol (checks after parsing, e.g. a device's)."""
    return field_error(protocol.path, protocol.source, where, message)


def unknown_field_message(key: str, known: set[str]) -> str:
    """Names an unknown key, the closest known one and all of them."""
    close = difflib.get_close_matches(key, sorted(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown field{hint}; known fields: {sorted(known)}"


class _Checker:
    def __init__(self, path: Path, text: str) -> None:
        self.path, self.text = path, text

    def fail(self, where: tuple[str | int, ...], expected: str, got: Any = None) -> ProtocolError:
        got_text = "" if got is None else f", got {got!r}"
        return field_error(self.path, self.text, where, f"expected {expected}{got_text}")

    def get(
        self,
        table: Mapping[str, Any],
        where: tuple[str | int, ...],
        key: str,
        kind: type | tuple[type, ...],
        expected: str,
        default: Any = ...,
    ) -> Any:
        if key not in table:
            if default is ...:
                raise self.fail((*where, key), f"{expected} (missing)")
            return default
        value = table[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if isinstance(value, bool) and bool not in kinds:
            raise self.fail((*where, key), expected, value)
        if not isinstance(value, kinds):
            raise self.fail((*where, key), expected, value)
        return value

    def allowed(
        self, table: Mapping[str, Any], where: tuple[str | int, ...], keys: set[str]
    ) -> None:
        """Refuse the first key of ``table`` not in ``keys``, at that key's own line."""
        for key in table:
            if key not in keys:
                message = unknown_field_message(key, keys)
                raise field_error(self.path, self.text, (*where, key), message)


def load_protocol(path: str | Path) -> Protocol:
    """Parse and check a protocol file; ProtocolError says what is wrong and where."""
    path = Path(path)
    text = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line, message = syntax_error_at(exc, text)
        at = f"{path}:{line}" if line else str(path)
        raise ProtocolError(f"{at}: not valid TOML: {message}") from None
    return parse_protocol(data, path, text)


def _read_text(path: Path) -> str:
    """The file's text, decoded as UTF-8 (TOML's encoding); ProtocolError if it cannot be.

    A byte-order mark at the start, which some editors write, is dropped: tomllib would refuse
    it as an invalid statement on line 1, where nothing visible is wrong.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:  # a ValueError, not an OSError
        line, column = undecodable_at(data, exc)
        raise ProtocolError(
            f"{path}: cannot read as UTF-8 text: line {line}, column {column}: byte "
            f"0x{data[exc.start]:02x} is not UTF-8 there ({exc.reason}); save the file as UTF-8"
        ) from None


def parse_protocol(data: Mapping[str, Any], path: Path, text: str = "") -> Protocol:
    """Check a loaded TOML mapping and expand its conditions."""
    c = _Checker(path, text)
    c.allowed(data, (), {"protocol", "settings", "tests", "participants"})
    head = c.get(data, (), "protocol", dict, "a [protocol] table")
    c.allowed(
        head,
        ("protocol",),
        {"name", "device", "variant", "seed", "description", "exercise_library"},
    )
    name = c.get(head, ("protocol",), "name", str, "a name")
    if not name.strip():
        # The name heads the report and results.json: a blank one names nothing.
        raise c.fail(("protocol", "name"), "a name (text that is not blank)", name)
    device = c.get(head, ("protocol",), "device", str, f"one of {sorted(DEVICE_CONTROLLERS)}")
    if device not in DEVICE_CONTROLLERS:
        raise c.fail(("protocol", "device"), f"one of {sorted(DEVICE_CONTROLLERS)}", device)
    variant = c.get(head, ("protocol",), "variant", str, "a device variant name", None)
    seed = c.get(head, ("protocol",), "seed", int, "an integer seed >= 0", 0)
    if seed < 0:
        # Every condition's random generators are seeded from it (numpy's SeedSequence
        # takes no negative seed); refused here, at its line, not by the first condition.
        raise c.fail(("protocol", "seed"), "an integer seed >= 0", seed)
    description = c.get(head, ("protocol",), "description", str, "text", "")
    library = c.get(head, ("protocol",), "exercise_library", str, "a file path", None)
    if library is not None and device not in EXERCISE_LIBRARY_DEVICES:
        raise c.fail(
            ("protocol", "exercise_library"),
            f"no exercise library on {device} (exercise libraries are files of "
            f"{', '.join(EXERCISE_LIBRARY_DEVICES)})",
        )
    library_path = None if library is None else (path.parent / library)
    settings = c.get(data, (), "settings", dict, "a [settings] table", {})

    raw_participants = c.get(
        data, (), "participants", list, "an array of [[participants]] tables", []
    )
    participants = [_participant(c, raw, i, device) for i, raw in enumerate(raw_participants)]
    ids = [p.id for p in participants]
    if len(set(ids)) != len(ids):
        raise c.fail(("participants",), "unique participant ids", ids)

    raw_tests = c.get(data, (), "tests", list, "an array of [[tests]] tables")
    if not raw_tests:
        raise c.fail(("tests",), "at least one [[tests]] table")
    controllers_valid = DEVICE_CONTROLLERS[device]
    tests_valid = DEVICE_TESTS[device]
    conditions: list[Condition] = []
    for i, raw in enumerate(raw_tests):
        where = ("tests", i)
        if not isinstance(raw, dict):
            raise c.fail(where, "a table", raw)
        c.allowed(raw, where, {"test", "controllers", "exercise", "participants"})
        test = c.get(raw, where, "test", str, f"one of the {device} tests {list(tests_valid)}")
        if test not in tests_valid:
            raise c.fail((*where, "test"), f"one of the {device} tests {list(tests_valid)}", test)
        controllers = c.get(
            raw, where, "controllers", list, f"a list of controllers from {list(controllers_valid)}"
        )
        if not controllers:
            raise c.fail(
                (*where, "controllers"), f"a non-empty list from {list(controllers_valid)}"
            )
        for controller_name in controllers:
            if controller_name not in controllers_valid:
                raise c.fail(
                    (*where, "controllers"),
                    f"controllers from {list(controllers_valid)}",
                    controller_name,
                )
            runs_it = TEST_CONTROLLERS.get((device, test), controllers_valid)
            if controller_name not in runs_it:
                raise c.fail(
                    (*where, "controllers"),
                    f"the controller of the {test} test, {list(runs_it)}",
                    controller_name,
                )
        exercise = c.get(
            raw, where, "exercise", dict, 'an exercise table, e.g. { kind = "ramp" }', {}
        )
        use_participants = c.get(
            raw, where, "participants", bool, "true or false", bool(participants)
        )
        if use_participants and not participants:
            raise c.fail(
                (*where, "participants"), "[[participants]] tables when a test uses participants"
            )
        if (device, test) in WORN_TESTS and not use_participants:
            raise c.fail(where, f"[[participants]] tables: the {test} test is worn by a person")
        for controller in controllers:
            for participant in participants if use_participants else [None]:
                cid = f"{test}/{controller}" + (f"/{participant.id}" if participant else "")
                if any(existing.id == cid for existing in conditions):
                    raise c.fail(
                        where, f"a test and controller listed once (condition {cid!r} repeats)"
                    )
                conditions.append(
                    Condition(
                        id=cid,
                        test=test,
                        controller=controller,
                        participant=participant,
                        exercise=dict(exercise),
                        seed=seed * 1000 + len(conditions),
                        repetitions=participant.repetitions if participant else 1,
                        test_index=i,
                    )
                )
    return Protocol(
        path,
        name,
        device,
        variant,
        seed,
        description,
        dict(settings),
        tuple(conditions),
        tuple(participants),
        text,
        library_path,
    )


_PARTICIPANT_KEYS = {"id", "repetitions", "exercises"}
"""A participant's own keys; every other key is a field of their PatientProfile."""
_PARTICIPANT_BODY = {
    "sex": "the participant's sex, 'male' or 'female'",
    "height_m": "the participant's stature [m]",
    "mass_kg": "the participant's body mass [kg]",
}
"""Profile fields a participant must give: they size and weigh the simulated arm, so a default
(a 1.75 m, 75 kg man) would run a different person's experiment in silence. Impairment, side and
the body error have neutral defaults (healthy, right, none)."""
PARTICIPANT_EXERCISES_DEVICES = ("raupex",)
"""The devices whose analysis reads a participant's own list of ``exercises`` and count of
``repetitions`` (RAUPEX's Table 4 and 5); elsewhere both are the test's, and a participant's
would be ignored."""


MAX_PARTICIPANT_REPETITIONS = 100
"""The most repetitions a participant's exercises take (RAUPEX's exercises, 1..100)."""
_REPETITIONS_EXPECTED = f"an integer within 1..{MAX_PARTICIPANT_REPETITIONS}"
MAX_ID_CHARACTERS = 64
"""A participant id's longest length: it is also their profile's pseudonym (1..64 characters)."""
MEAN_ROW_ID = "mean"
BY_SPEED_ROW_ID = "by_speed"
RESERVED_PARTICIPANT_IDS = (MEAN_ROW_ID, BY_SPEED_ROW_ID)
"""The last parts of the ids of results rows over several conditions (RAUPEX's
``active/fsm/mean``, ``passive/impedance/mean``, ``active/fsm/by_speed``): a participant of such
an id would give a condition the id of one of those rows. Refused on every device, so that a
file keeps its ids whichever analysis reads it."""


def _participant_id(c: _Checker, raw: Mapping[str, Any], where: tuple[str | int, ...]) -> str:
    """A participant's ``id``: the last part of their conditions' ids (``tracking/DF/P1``).

    It names the participant's rows in results.json and their recording topics, so it must be
    text of 1..64 characters, not blank, without "/" (which separates an id's parts) and none
    of ``RESERVED_PARTICIPANT_IDS``.
    """
    pid: str = c.get(raw, where, "id", str, "a participant id")
    expected = f"a participant id (text of 1..{MAX_ID_CHARACTERS} characters, not blank)"
    at = (*where, "id")
    if not pid.strip() or len(pid) > MAX_ID_CHARACTERS:
        raise c.fail(at, expected, pid)
    if "/" in pid:
        raise c.fail(
            at,
            "a participant id without '/' (it separates the parts of a condition id, "
            "test/controller/participant)",
            pid,
        )
    if pid in RESERVED_PARTICIPANT_IDS:
        raise c.fail(
            at,
            f"a participant id other than {' and '.join(map(repr, RESERVED_PARTICIPANT_IDS))} "
            f"(the last parts of the ids of results rows over all participants, e.g. "
            f"'active/fsm/{MEAN_ROW_ID}')",
            pid,
        )
    return pid


def _participant(c: _Checker, raw: Any, i: int, device: str) -> Participant:
    """The ``i``-th ``[[participants]]`` table: its keys, id, repetitions, exercises, profile."""
    where: tuple[str | int, ...] = ("participants", i)
    if not isinstance(raw, dict):
        raise c.fail(where, "a table", raw)
    if "exercises" in raw and device not in PARTICIPANT_EXERCISES_DEVICES:
        raise c.fail(
            (*where, "exercises"),
            f"no participant exercises on {device} (its tests set the exercise in [[tests]]; "
            f"a participant's own list is read on {', '.join(PARTICIPANT_EXERCISES_DEVICES)})",
        )
    if "repetitions" in raw and device not in PARTICIPANT_EXERCISES_DEVICES:
        raise c.fail(
            (*where, "repetitions"),
            f"no participant repetitions on {device} (its tests set them in their exercise; "
            f"a participant's own count is read on {', '.join(PARTICIPANT_EXERCISES_DEVICES)})",
        )
    c.allowed(raw, where, _PARTICIPANT_KEYS | {f.name for f in fields(PatientProfile)})
    pid = _participant_id(c, raw, where)
    repetitions = c.get(raw, where, "repetitions", int, _REPETITIONS_EXPECTED, 1)
    if not 1 <= repetitions <= MAX_PARTICIPANT_REPETITIONS:
        raise c.fail((*where, "repetitions"), _REPETITIONS_EXPECTED, repetitions)
    exercises = c.get(raw, where, "exercises", list, "a list of exercise names", [])
    for k, exercise in enumerate(exercises):
        if not isinstance(exercise, str):
            raise c.fail((*where, "exercises", k), "an exercise name (text)", exercise)
    for key, expected in _PARTICIPANT_BODY.items():
        if key not in raw:
            raise c.fail((*where, key), f"{expected} (missing)")
    profile_fields = {k: v for k, v in raw.items() if k not in _PARTICIPANT_KEYS}
    profile_fields.setdefault("pseudonym", pid)
    try:
        profile = PatientProfile.from_mapping(profile_fields)
    except PatientError as exc:
        # The profile's message already says what was expected ("mass_kg must be ..."), so it
        # is not dressed as "expected ...".
        field_name = str(exc).split(" ", 1)[0]
        at = (*where, field_name) if field_name in raw else where
        raise field_error(c.path, c.text, at, str(exc)) from None
    return Participant(pid, profile, repetitions, tuple(exercises))
