"""The one command schema for every source: the console, the bus and the protocol runner.

``parse_command`` checks the shape of a command (known op, required fields, types, sizes) and
never looks at the engine's state; the engine checks what depends on state (no start while a trip
is latched, no device switch while running) and device-specific values (parameter ranges, modes).
Every rejection carries a reason a person can act on.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

OPS = (
    "start",
    "pause",
    "stop",
    "estop",
    "reset",
    "set_mode",
    "set_params",
    "select_exercise",
    "select_device",
    "set_patient",
)

DEVICES = ("myoshirt", "raupex", "cable4")

MAX_COMMAND_BYTES = 16_384

# Fields each op requires (name -> accepted Python types) and those it may carry.
_REQUIRED: dict[str, dict[str, tuple[type, ...]]] = {
    "set_mode": {"mode": (str,)},
    "set_params": {"params": (dict,)},
    "select_exercise": {"exercise": (dict,)},
    "select_device": {"device": (str,)},
    "set_patient": {"patient": (dict,)},
}
_OPTIONAL: dict[str, dict[str, tuple[type, ...]]] = {
    "estop": {"reason": (str,)},
    "reset": {"confirm": (bool,)},
}
_COMMON_OPTIONAL: dict[str, tuple[type, ...]] = {"source": (str,), "id": (str, int)}

MAX_ID_CHARS = 128
"""The longest text ``id`` [characters]: a tag, not a payload."""
MAX_ID_INTEGER = 2**53 - 1
"""The largest integer ``id`` in magnitude: what every JSON reader holds exactly (a double's
integer range); a larger one came back rounded to clients in JavaScript."""


_JSON_NAMES: dict[type, str] = {
    str: "text",
    int: "an integer",
    float: "a number",
    bool: "true or false",
    dict: "an object",
    list: "an array",
    type(None): "null",
}
"""The JSON name of what a Python type decodes from, for messages to clients of any language."""


def usable_id(value: object) -> str | int | None:
    """``value`` if it can tag a command (text of up to ``MAX_ID_CHARS`` characters, or an
    integer within ``MAX_ID_INTEGER``), else None: what a reply or an event may echo."""
    if isinstance(value, str) and len(value) <= MAX_ID_CHARS:
        return value
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) <= MAX_ID_INTEGER:
        return value
    return None


def json_type(value: object) -> str:
    """What ``value`` is in JSON's words (``"null"``, ``"an object"``, ...), for a message."""
    for kind in (bool, int, float, str, dict, list, type(None)):  # bool before int
        if isinstance(value, kind):
            return _JSON_NAMES[kind]
    return type(value).__name__


class CommandError(ValueError):
    """A command that was refused; ``str(error)`` is the reason."""


@dataclass(frozen=True)
class Command:
    """A validated command.

    Attributes:
        op: one of OPS.
        args: the op's fields (read-only).
        source: who sent it ("ui", "bus", "protocol", ...), for events and logs.
        id: the sender's own tag (text or integer), carried into the command's events so
            that a client can tell which of its commands an event answers; None if untagged.
    """

    op: str
    args: Mapping[str, Any] = field(default_factory=dict)
    source: str = "api"
    id: str | int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "args", MappingProxyType(dict(self.args)))


def parse_command(raw: object, source: str = "api") -> Command:
    """A Command from a JSON string/bytes or a mapping; CommandError says why not.

    An emergency stop is never refused for its form: a JSON object whose ``op`` is
    ``"estop"`` (or one of whose repeated ``op`` keys is) stops, whatever else is wrong with
    it, and its reason says what was. A buggy client's e-stop must still stop the device.
    Only what cannot be read as a JSON object at all (too large, not JSON) is refused.
    """
    problem: str | None = None
    if isinstance(raw, (bytes, bytearray)):
        if len(raw) > MAX_COMMAND_BYTES:
            raise CommandError(f"command is {len(raw)} bytes; the limit is {MAX_COMMAND_BYTES}")
        data = bytes(raw)
        try:
            raw = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            problem = f"command is not UTF-8: {exc}"
            raw = data.decode("utf-8", errors="replace")
    if isinstance(raw, str):
        if len(raw) > MAX_COMMAND_BYTES:
            raise CommandError(
                f"command is {len(raw)} characters; the limit is {MAX_COMMAND_BYTES}"
            )
        repeated: list[tuple[str, object, object]] = []
        try:
            raw = json.loads(raw, object_pairs_hook=noting_repeated_keys(repeated))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise CommandError(problem or f"command is not valid JSON: {exc}") from None
        if repeated and problem is None:
            key = repeated[0][0]
            problem = f"field {key!r} appears more than once; each field must be given once"
        if any(k == "op" and "estop" in (a, b) for k, a, b in repeated):
            assert isinstance(raw, dict)
            raw["op"] = "estop"
    if isinstance(raw, Mapping) and raw.get("op") == "estop":
        try:
            if problem is not None:
                raise CommandError(problem)
            return _validated(raw, source)
        except CommandError as exc:
            reason = raw.get("reason")
            said = f" ({reason})" if isinstance(reason, str) and reason else ""
            why = f"emergency stop{said}; its request was malformed: {exc}"
            return Command(
                op="estop", args={"reason": why}, source=source, id=usable_id(raw.get("id"))
            )
    if problem is not None:
        raise CommandError(problem)
    return _validated(raw, source)


def noting_repeated_keys(
    repeated: list[tuple[str, object, object]],
) -> Callable[[list[tuple[str, Any]]], dict[str, Any]]:
    """A ``json.loads`` object hook that keeps the last value of a repeated key, as JSON
    parsers do, and notes (key, earlier, later) in ``repeated``: a proxy or a log that read
    the first would otherwise see another command than the engine runs."""

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                repeated.append((key, out[key], value))
            out[key] = value
        return out

    return hook


def _validated(raw: object, source: str) -> Command:
    """The Command of a decoded ``raw`` (shape checks only)."""
    if not isinstance(raw, Mapping):
        raise CommandError(f"command must be a JSON object, got {json_type(raw)}")
    if "op" not in raw:
        raise CommandError(f"command has no 'op'; it must be one of {list(OPS)}")
    op = raw.get("op")
    if not isinstance(op, str) or op not in OPS:
        raise CommandError(f"'op' must be one of {list(OPS)}, got {op!r}")
    required = _REQUIRED.get(op, {})
    allowed = {**required, **_OPTIONAL.get(op, {}), **_COMMON_OPTIONAL}
    for name in raw:
        if name != "op" and name not in allowed:
            raise CommandError(f"{op}: unexpected field {name!r}; allowed: {sorted(allowed)}")
    for name in required:
        if name not in raw:
            raise CommandError(f"{op}: missing field {name!r}")
    for name, types in allowed.items():
        if name in raw and (
            not isinstance(raw[name], types) or (bool not in types and isinstance(raw[name], bool))
        ):
            names = " or ".join(_JSON_NAMES[t] for t in types)
            raise CommandError(f"{op}: field {name!r} must be {names}, got {json_type(raw[name])}")
    ident = raw.get("id")
    if isinstance(ident, str) and len(ident) > MAX_ID_CHARS:
        raise CommandError(
            f"{op}: field 'id' must be at most {MAX_ID_CHARS} characters, got {len(ident)}"
        )
    if isinstance(ident, int) and abs(ident) > MAX_ID_INTEGER:
        raise CommandError(
            f"{op}: field 'id' must be an integer within ±{MAX_ID_INTEGER} (2^53 - 1), "
            f"got one of {len(str(abs(ident)))} digits"
        )
    if op == "select_device" and raw["device"] not in DEVICES:
        raise CommandError(
            f"select_device: device must be one of {list(DEVICES)}, got {raw['device']!r}"
        )
    args = {k: v for k, v in raw.items() if k not in ("op", "source", "id")}
    return Command(op=op, args=args, source=str(raw.get("source", source)), id=usable_id(ident))
