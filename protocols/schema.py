"""Protocol files: TOML, schema-checked, expanded into independent conditions.

A protocol names a device, its tests and (for worn devices) its participants; every
(test, controller, participant) is one condition, run on its own engine with its own seed.
A bad file raises ProtocolError naming the file, the line, the field and what was expected.

Layout (docs/protocols.md)::

    [protocol]
    name = "myoshirt_testbench"
    device = "myoshirt"
    variant = "testbench"            # device-specific, optional
    seed = 1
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

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.patient import PatientError, PatientProfile

TESTS = ("step", "ramp", "sine", "tracking", "active", "passive", "cubic")
DEVICE_CONTROLLERS = {
    "myoshirt": ("DF", "DFF", "IF", "unpowered"),
    "raupex": ("fsm", "impedance"),
    "cable4": ("pd_ff",),
}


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
    """

    id: str
    test: str
    controller: str
    participant: Participant | None
    exercise: Mapping[str, Any]
    seed: int
    repetitions: int = 1


@dataclass(frozen=True)
class Protocol:
    """A parsed protocol file."""

    path: Path
    name: str
    device: str
    variant: str | None
    seed: int
    description: str
    settings: Mapping[str, Any]
    conditions: tuple[Condition, ...] = field(default_factory=tuple)


def _line_of(text: str, path: tuple[str | int, ...]) -> int | None:
    """Best-effort line number of a field in the TOML text (1-based)."""
    lines = text.splitlines()
    start = 0
    for i, part in enumerate(path):
        if isinstance(part, int):
            continue
        nxt = path[i + 1] if i + 1 < len(path) else None
        if isinstance(nxt, int):
            header = re.compile(rf"^\s*\[\[\s*{re.escape(part)}\s*\]\]")
            hits = [n for n in range(start, len(lines)) if header.match(lines[n])]
            if len(hits) > nxt:
                start = hits[nxt]
                continue
            return None
        table = re.compile(rf"^\s*\[\s*{re.escape(part)}\s*\]")
        key = re.compile(rf"^\s*{re.escape(part)}\s*=|[{{,]\s*{re.escape(part)}\s*=")
        for n in range(start, len(lines)):
            if table.match(lines[n]) or key.search(lines[n]):
                start = n
                break
        else:
            return None
    return start + 1


class _Checker:
    def __init__(self, path: Path, text: str) -> None:
        self.path, self.text = path, text

    def fail(self, where: tuple[str | int, ...], expected: str, got: Any = None) -> ProtocolError:
        dotted = "".join(
            f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(where)
        )
        line = _line_of(self.text, where)
        at = f"{self.path}:{line}" if line else str(self.path)
        got_text = "" if got is None else f", got {got!r}"
        return ProtocolError(f"{at}: field '{dotted}': expected {expected}{got_text}")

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
        for key in table:
            if key not in keys:
                raise self.fail((*where, key), f"one of the known fields {sorted(keys)}", key)


def load_protocol(path: str | Path) -> Protocol:
    """Parse and check a protocol file; ProtocolError says what is wrong and where."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{path}: not valid TOML: {exc}") from None
    return parse_protocol(data, path, text)


def parse_protocol(data: Mapping[str, Any], path: Path, text: str = "") -> Protocol:
    """Check a loaded TOML mapping and expand its conditions."""
    c = _Checker(path, text)
    c.allowed(data, (), {"protocol", "settings", "tests", "participants"})
    head = c.get(data, (), "protocol", dict, "a [protocol] table")
    c.allowed(head, ("protocol",), {"name", "device", "variant", "seed", "description"})
    name = c.get(head, ("protocol",), "name", str, "a name")
    device = c.get(head, ("protocol",), "device", str, f"one of {sorted(DEVICE_CONTROLLERS)}")
    if device not in DEVICE_CONTROLLERS:
        raise c.fail(("protocol", "device"), f"one of {sorted(DEVICE_CONTROLLERS)}", device)
    variant = c.get(head, ("protocol",), "variant", str, "a device variant name", None)
    seed = c.get(head, ("protocol",), "seed", int, "an integer seed", 0)
    description = c.get(head, ("protocol",), "description", str, "text", "")
    settings = c.get(data, (), "settings", dict, "a [settings] table", {})

    participants: list[Participant] = []
    raw_participants = c.get(
        data, (), "participants", list, "an array of [[participants]] tables", []
    )
    for i, raw in enumerate(raw_participants):
        where = ("participants", i)
        if not isinstance(raw, dict):
            raise c.fail(where, "a table", raw)
        pid = c.get(raw, where, "id", str, "a participant id")
        repetitions = c.get(raw, where, "repetitions", int, "an integer >= 1", 1)
        if repetitions < 1:
            raise c.fail((*where, "repetitions"), "an integer >= 1", repetitions)
        exercises = c.get(raw, where, "exercises", list, "a list of exercise names", [])
        profile_fields = {
            k: v for k, v in raw.items() if k not in ("id", "repetitions", "exercises")
        }
        profile_fields.setdefault("pseudonym", pid)
        try:
            profile = PatientProfile.from_mapping(profile_fields)
        except PatientError as exc:
            field_name = str(exc).split(" ", 1)[0]
            key = field_name if field_name in raw else "id"
            raise c.fail((*where, key), str(exc)) from None
        participants.append(
            Participant(pid, profile, repetitions, tuple(str(e) for e in exercises))
        )
    ids = [p.id for p in participants]
    if len(set(ids)) != len(ids):
        raise c.fail(("participants",), "unique participant ids", ids)

    raw_tests = c.get(data, (), "tests", list, "an array of [[tests]] tables")
    if not raw_tests:
        raise c.fail(("tests",), "at least one [[tests]] table")
    controllers_valid = DEVICE_CONTROLLERS[device]
    conditions: list[Condition] = []
    for i, raw in enumerate(raw_tests):
        where = ("tests", i)
        if not isinstance(raw, dict):
            raise c.fail(where, "a table", raw)
        c.allowed(raw, where, {"test", "controllers", "exercise", "participants"})
        test = c.get(raw, where, "test", str, f"one of {list(TESTS)}")
        if test not in TESTS:
            raise c.fail((*where, "test"), f"one of {list(TESTS)}", test)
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
                    )
                )
    return Protocol(
        path, name, device, variant, seed, description, dict(settings), tuple(conditions)
    )
