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

_JSON = zenoh.Encoding.APPLICATION_JSON


class BusConnectError(ConnectionError):
    """No session could be opened to the given endpoints (nothing there, or credentials refused)."""


def open_session(
    connect: Sequence[str] | None = None, zenoh_config: str | Path | None = None
) -> zenoh.Session:
    """A client session to ``connect`` (default tcp/127.0.0.1:7447) with the file's credentials."""
    config = bus_config.client_config(zenoh_config, connect)
    endpoints = bus_config.get(config, "connect/endpoints") or []
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise BusConnectError(
            f"cannot open a session to {bus_config.describe(endpoints)}: nothing listens there, "
            f"or it refused these credentials ({str(exc).split(' at ')[0]})"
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


def get_status(
    session: zenoh.Session, station: str, timeout_s: float = 2.0
) -> dict[str, Any] | None:
    """The station's status answer, or None if none came within ``timeout_s``."""
    for reply in session.get(StationKeys(station).status, timeout=timeout_s):
        if reply.ok is not None:
            value = decode(reply.ok.payload)
            if isinstance(value, dict):
                return value
    return None


def send_command(
    session: zenoh.Session,
    station: str,
    command: str | bytes | Mapping[str, Any],
    timeout_s: float = 2.0,
) -> dict[str, Any]:
    """Send one command to ``rehab/<station>/cmd``; the station's reply, or a local failure
    reply ``{"ok": false, "error": ...}`` when none came (station absent, channel off, or
    these credentials may not command: the access-control policy drops the query silently)."""
    key = StationKeys(station).cmd
    if isinstance(command, Mapping):
        payload = json.dumps(dict(command)).encode()
    elif isinstance(command, str):
        # A command line's bytes that are not UTF-8 reach Python as lone surrogates; they go
        # out as they came, and the station refuses them with its reason.
        payload = command.encode("utf-8", "surrogateescape")
    else:
        payload = bytes(command)
    for reply in session.get(key, payload=payload, encoding=_JSON, timeout=timeout_s):
        if reply.ok is not None:
            value = decode(reply.ok.payload)
            if isinstance(value, dict) and isinstance(value.get("ok"), bool):
                return value
            return {"ok": False, "error": f"malformed reply from {key}: {value!r}"}
        if reply.err is not None:
            return {
                "ok": False,
                "error": f"error reply from {key}: {reply.err.payload.to_string()}",
            }
    return {
        "ok": False,
        "error": (
            f"no reply from {key} within {timeout_s:g} s: the station is not running, its command "
            "channel is off, or these credentials may not command"
        ),
    }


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
