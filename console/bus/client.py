"""Client side of the bus: open a session, find stations, query status, send a command, and
follow a state stream's rate and losses."""

from __future__ import annotations

import collections
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from console.bus import config as bus_config
from console.bus.keys import ALL_ALIVE, StationKeys, station_of
from sim.commands import MAX_COMMAND_BYTES

_JSON = zenoh.Encoding.APPLICATION_JSON


class BusConnectError(ConnectionError):
    """No session could be opened to the given endpoints (nothing there, or credentials refused)."""


def open_session(
    connect: Sequence[str] | None = None, zenoh_config: str | Path | None = None
) -> zenoh.Session:
    """A client session to ``connect`` (default tcp/127.0.0.1:7447) with the file's credentials.

    Raises:
        BusConfigError: a bad configuration file or endpoint.
        BusConnectError: no session (nothing listens there, or it refused the credentials).
    """
    config = bus_config.client_config(zenoh_config, connect)
    endpoints = bus_config.get(config, "connect/endpoints") or []
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise BusConnectError(
            f"cannot open a session to {bus_config.describe(endpoints)}: nothing listens there, "
            f"or it refused these credentials ({bus_config.zenoh_reason(exc)})"
        ) from None


def decode(payload: zenoh.ZBytes | bytes) -> Any:
    """The JSON value of a payload; None when it is not JSON."""
    data = payload if isinstance(payload, bytes) else payload.to_bytes()
    try:
        return json.loads(data)
    except (UnicodeDecodeError, ValueError):
        return None


def alive_stations(session: zenoh.Session, timeout_s: float = 1.0) -> list[str]:
    """Names of the stations whose liveliness token is present, sorted."""
    names = set()
    for reply in session.liveliness().get(ALL_ALIVE, timeout=timeout_s):
        if reply.ok is not None:
            names.add(station_of(str(reply.ok.key_expr)))
    return sorted(n for n in names if n)


@dataclass(frozen=True)
class _Answer:
    """What one query got: the first answer's JSON value, or why there was none."""

    answered: bool
    value: Any = None
    error: str | None = None
    """Text of an error reply (Zenoh's own ``Timeout`` when a known queryable did not answer)."""
    timed_out: bool = False


def _ask(
    session: zenoh.Session, key: str, timeout_s: float, payload: bytes | None = None
) -> _Answer:
    """Query ``key`` and wait for its first answer, or for the query to end without one."""
    error = None
    replies = (
        session.get(key, timeout=timeout_s)
        if payload is None
        else session.get(key, payload=payload, encoding=_JSON, timeout=timeout_s)
    )
    for reply in replies:
        if reply.ok is not None:
            return _Answer(True, decode(reply.ok.payload))
        if reply.err is not None and error is None:
            error = bus_config.zenoh_reason(reply.err.payload.to_string())
    # A query no queryable matches ends at once without a reply; one that a queryable known to
    # this session leaves unanswered ends at the timeout with Zenoh's own "Timeout" error reply.
    if error == "Timeout":
        return _Answer(False, timed_out=True)
    return _Answer(False, error=error)


def _absent(session: zenoh.Session, station: str) -> str | None:
    """Why ``station`` is not on the bus as this session sees it, or None if it is alive."""
    alive = alive_stations(session)
    if station in alive:
        return None
    return (
        f"no station {station!r} is alive on the bus (stations alive: "
        f"{', '.join(alive) if alive else 'none'})"
    )


def get_status(
    session: zenoh.Session, station: str, timeout_s: float = 2.0
) -> dict[str, Any] | None:
    """The station's status answer, or None if none came within ``timeout_s``."""
    return ask_status(session, station, timeout_s)[0]


def ask_status(
    session: zenoh.Session, station: str, timeout_s: float = 2.0
) -> tuple[dict[str, Any] | None, str]:
    """The station's status and ``""``, or None and why no status came (for a message)."""
    key = StationKeys(station).status
    answer = _ask(session, key, timeout_s)
    if answer.answered and isinstance(answer.value, dict):
        return answer.value, ""
    if answer.answered:
        return None, f"the answer on {key} is not a status: {answer.value!r}"
    if answer.timed_out:
        return None, f"no answer on {key} within {timeout_s:g} s (the query timed out)"
    if answer.error is not None:
        return None, f"the query on {key} ended with an error: {answer.error}"
    absent = _absent(session, station)
    return None, (
        f"no queryable answered on {key}; "
        + (absent or "the station is alive, but these credentials may not query its status")
    )


@dataclass(frozen=True)
class CommandOutcome:
    """One command's exchange.

    Attributes:
        reply: the station's reply (``{"ok": true}`` or ``{"ok": false, "error": ...}``), or a
            local one, ``{"ok": false, "error": "no reply ..."}``, saying why none came.
        answered: whether the station's command channel replied (accepted or rejected).
    """

    reply: dict[str, Any]
    answered: bool


def _command_payload(command: str | bytes | Mapping[str, Any]) -> bytes:
    if isinstance(command, Mapping):
        return json.dumps(dict(command)).encode()
    if isinstance(command, str):
        # A command line's bytes that are not UTF-8 reach Python as lone surrogates; they go
        # out as they came, and the station refuses them with its reason.
        return command.encode("utf-8", "surrogateescape")
    return bytes(command)


def _nobody_serves(session: zenoh.Session, station: str) -> str:
    """Why no command queryable at ``rehab/<station>/cmd`` is known to this session."""
    absent = _absent(session, station)
    if absent is not None:
        return absent
    status = get_status(session, station, timeout_s=1.0)
    bus = status.get("bus") if status else None
    enabled = bus.get("commands_enabled") if isinstance(bus, dict) else None
    if enabled is False:
        return (
            f"station {station!r} runs with its command channel off (rehab serve without "
            "--bus-commands)"
        )
    if enabled is True:
        return (
            f"station {station!r} serves commands to its {bus_config.COMMAND_ROLE} role only, "
            "and these credentials are not that role's"
        )
    return (
        f"station {station!r} is alive, but its command channel is off or hidden from these "
        "credentials"
    )


def exchange_command(
    session: zenoh.Session,
    station: str,
    command: str | bytes | Mapping[str, Any],
    timeout_s: float = 2.0,
) -> CommandOutcome:
    """Send one command to ``rehab/<station>/cmd``; the station's reply, or why none came.

    No reply comes, and ``error`` starts with ``no reply``: at once when nobody serves commands
    at that key for this session (no such station, its command channel off, or credentials the
    access-control policy hides the channel from); after ``timeout_s`` when the query or its
    answer was lost on the way (a command over the 1 MiB a session receives, a stalled station).
    """
    key = StationKeys(station).cmd
    payload = _command_payload(command)
    answer = _ask(session, key, timeout_s, payload)
    if answer.answered:
        value = answer.value
        if isinstance(value, dict) and isinstance(value.get("ok"), bool):
            return CommandOutcome(value, True)
        error = f"no valid reply from {key}: the answer is not a command reply: {value!r}"
    elif answer.timed_out:
        error = f"no reply from {key} within {timeout_s:g} s: the query timed out"
        if len(payload) > bus_config.MAX_MESSAGE_BYTES:
            error += (
                f"; the command is {len(payload)} bytes, over the {bus_config.MAX_MESSAGE_BYTES} "
                f"a station's session receives, so it was dropped on the way (a command may "
                f"have up to {MAX_COMMAND_BYTES} bytes)"
            )
        else:
            error += " (the station is stalled or unreachable, or the query was dropped on the way)"
    elif answer.error is not None:
        error = f"no reply from {key}: the query ended with an error: {answer.error}"
    else:
        error = (
            f"no reply from {key}: nobody serves commands at that key, so no queryable "
            f"answered; {_nobody_serves(session, station)}"
        )
    return CommandOutcome({"ok": False, "error": error}, False)


def send_command(
    session: zenoh.Session,
    station: str,
    command: str | bytes | Mapping[str, Any],
    timeout_s: float = 2.0,
) -> dict[str, Any]:
    """Send one command to ``rehab/<station>/cmd``; the station's reply, or a local failure
    reply ``{"ok": false, "error": "no reply ..."}`` when none came (``exchange_command``)."""
    return exchange_command(session, station, command, timeout_s).reply


@dataclass
class StreamStats:
    """Rate and losses of one station's state stream, from the samples' ``seq``.

    Attributes:
        window_s: span of the rate estimate [s].
        received: samples seen.
        drops: samples missing from seq gaps.
        restarts: times seq went backwards (the station restarted).
        latest: the last sample.
    """

    window_s: float = 1.0
    received: int = 0
    drops: int = 0
    restarts: int = 0
    last_seq: int | None = None
    latest: dict[str, Any] = field(default_factory=dict)
    _times: collections.deque[float] = field(default_factory=collections.deque, repr=False)
    _first_s: float | None = field(default=None, repr=False)

    def update(self, sample: Mapping[str, Any], now_s: float) -> None:
        """Count one sample received at ``now_s`` [s, monotonic]."""
        seq = sample.get("seq")
        if isinstance(seq, int) and not isinstance(seq, bool):
            if self.last_seq is not None:
                if seq > self.last_seq + 1:
                    self.drops += seq - self.last_seq - 1
                elif seq <= self.last_seq:
                    self.restarts += 1
            self.last_seq = seq
        self.received += 1
        self.latest = dict(sample)
        if self._first_s is None:
            self._first_s = now_s
        self._times.append(now_s)
        self._trim(now_s)

    def _trim(self, now_s: float) -> None:
        while self._times and self._times[0] < now_s - self.window_s:
            self._times.popleft()

    def rate_hz(self, now_s: float) -> float:
        """Samples per second over the last ``window_s`` [Hz].

        Until the stream has run for a whole window, over the time it has run: counting the
        first half second's samples against a full second read a 200 Hz stream as 100 Hz.
        """
        self._trim(now_s)
        if self._first_s is None:
            return 0.0
        span = min(self.window_s, now_s - self._first_s)
        return len(self._times) / span if span > 0.0 else 0.0
