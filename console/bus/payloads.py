"""The JSON payloads of the bus (schemas in ``console/bus/schemas/``) and their encoding.

Encoding is strict JSON (RFC 8259): a non-finite number (a NaN signal after a sensor fault)
becomes ``null`` rather than the ``NaN`` token most parsers refuse.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from typing import Any

from protocols.recording import snapshot_record
from sim.commands import MAX_COMMAND_BYTES, noting_repeated_keys, usable_id
from sim.engine import Engine, Event, Snapshot

BUS_SCHEMA_VERSION = 1
"""Version of the key expressions and payloads below; bumped on any incompatible change."""


def _default(value: Any) -> Any:
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, (set, frozenset)):
        return sorted(value, key=str)
    item = getattr(value, "item", None)  # numpy scalars and 0-d arrays
    if callable(item):
        return item()
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    return str(value)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def encode(obj: Any) -> bytes:
    """Compact strict-JSON bytes of ``obj`` (non-finite numbers as null)."""
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)
    except ValueError:
        plain = json.loads(json.dumps(obj, default=_default))
        text = json.dumps(_finite(plain), separators=(",", ":"), allow_nan=False)
    return text.encode()


def state_payload(snapshot: Snapshot, seq: int) -> dict[str, Any]:
    """One state sample: the shared flat snapshot record with the bus's sample counter.

    ``seq`` counts published samples (+1 each, so a gap means lost samples) and ``tick`` is
    the engine's tick counter; ``wall_ns`` is the engine's wall clock at the tick [ns].
    """
    record = snapshot_record(snapshot)
    record["seq"] = seq
    record["tick"] = snapshot.seq
    record["wall_ns"] = snapshot.wall_ns
    return record


def event_payload(event: Event, seq: int, station: str) -> dict[str, Any]:
    """One event sample; ``seq`` counts this station's events (+1 each)."""
    return {
        "seq": seq,
        "station": station,
        "kind": event.kind,
        "t": event.t_s,
        "wall_ns": time.time_ns(),
        "data": dict(event.data),
    }


def patient_profile_id(status: Mapping[str, Any], patient: Mapping[str, Any]) -> str | None:
    """The pseudonym of the profile in use (profiles are stored under unique pseudonyms)."""
    for source in (patient, status.get("patient_profile") or {}):
        pseudonym = source.get("pseudonym") if isinstance(source, Mapping) else None
        if isinstance(pseudonym, str) and pseudonym:
            return pseudonym
    return None


def status_payload(engine: Engine, station: str, bus: Mapping[str, Any]) -> dict[str, Any]:
    """The status answer: the engine's status, the station, the profile id and bus figures."""
    status = engine.status()
    return {
        **status,
        "station": station,
        "bus_schema_version": BUS_SCHEMA_VERSION,
        "patient_profile_id": patient_profile_id(status, engine.patient),
        "bus": dict(bus),
    }


def command_for_engine(payload: bytes) -> tuple[object, str | int | None]:
    """What to hand ``Engine.submit`` for a bus command, and the command's ``id`` to echo.

    A JSON object gets its ``source`` pinned to ``"bus"`` (a client cannot pose as the console
    in the event log). Anything that is not a well-formed object within the size limit is
    passed on as the raw bytes, so the one command validator gives the reason.
    """
    if len(payload) > MAX_COMMAND_BYTES:
        return payload, None
    repeated: list[tuple[str, object, object]] = []
    try:
        obj = json.loads(payload.decode("utf-8"), object_pairs_hook=noting_repeated_keys(repeated))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return payload, None
    if not isinstance(obj, dict) or repeated:
        # The raw bytes go to the validator, which names the repeated key (or stops, for an
        # e-stop).
        return payload, None
    if isinstance(obj.get("source"), str):
        obj["source"] = "bus"
    return obj, usable_id(obj.get("id"))


def command_reply(
    ok: bool, error: str | None = None, ident: str | int | None = None
) -> dict[str, Any]:
    """``{"ok": true}`` or ``{"ok": false, "error": reason}``, with the command's ``id`` if it had one."""
    reply: dict[str, Any] = {"ok": True} if ok else {"ok": False, "error": error or "rejected"}
    if ident is not None:
        reply["id"] = ident
    return reply
