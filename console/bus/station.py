"""One station on the Zenoh bus: state samples, events, the status query, the command channel.

Key expressions (``console/bus/keys.py``): ``rehab/<station>/state`` (a JSON sample every
``1/state_rate_hz``), ``rehab/<station>/event``, ``rehab/<station>/status`` (queryable),
``rehab/<station>/cmd`` (queryable, off unless enabled and secured) and the liveliness token
``rehab/<station>/alive`` while the station runs.

The engine calls the observer on its own thread every tick; the observer only decimates and
hands the snapshot to a queue (no encoding, no I/O, never blocks). A publisher thread encodes and
puts, and skips the encoding while no subscriber matches the state key.

State goes out with congestion control ``DROP``: a slow subscriber loses samples, visible to it
as ``seq`` gaps, and never stalls the station. Samples are batched by Zenoh rather than sent
``express``: one link write per sample overflowed the link's short queue in bursts and lost
samples, batching did not, at no latency cost measured on loopback. Events go out reliably
(``BLOCK``) at a higher priority. If the publisher thread falls more than ``MAX_BACKLOG``
samples behind, state samples are dropped at the queue (counted in the status); events never are.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import queue
import threading
from pathlib import Path
from typing import Any

import zenoh

from console.bus import config as bus_config
from console.bus.keys import BusConfigError, StationKeys
from console.bus.payloads import (
    command_for_engine,
    command_reply,
    encode,
    event_payload,
    state_payload,
    status_payload,
)
from sim.engine import Engine, Event, Snapshot

log = logging.getLogger(__name__)

MAX_BACKLOG = 2000
"""State samples waiting for the publisher thread beyond which new ones are dropped (2 s at 1 kHz)."""

_JSON = zenoh.Encoding.APPLICATION_JSON
_STATE, _EVENT = 0, 1
_STOP = object()


def _matching(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matches (the property is a MatchingStatus in zenoh 1.10, a bool in
    its type stubs)."""
    status: Any = publisher.matching_status
    return bool(getattr(status, "matching", status))


class BusStartError(OSError):
    """The station's Zenoh session could not be opened (an OSError, like a port in use)."""


class BusStation:
    """Publishes one engine on the bus and serves its status and (optionally) its commands.

    Args:
        engine: the engine to publish; its observers and listeners get this station's hooks.
        station: station name, the ``<station>`` chunk of every key (``keys.STATION_PATTERN``).
        zenoh_config: path of a Zenoh JSON5 configuration; None uses the secure defaults
            (peer on tcp/127.0.0.1:7447, no multicast scouting).
        state_rate_hz: state samples per second [Hz], within (0, engine tick rate]; the
            engine's tick rate (1 kHz) publishes every tick.
        commands_enabled: serve ``rehab/<station>/cmd``. Refused with BusSecurityError unless
            the configuration authenticates clients and lets only the therapist role query it.

    Raises:
        BusConfigError: a bad station name, rate or configuration file.
        BusSecurityError: commands asked for on a configuration that does not secure them.
    """

    def __init__(
        self,
        engine: Engine,
        station: str,
        *,
        zenoh_config: str | Path | None = None,
        state_rate_hz: float = 200.0,
        commands_enabled: bool = False,
    ) -> None:
        self.keys = StationKeys(station)
        self.station = station
        tick_rate_hz = 1.0 / engine.dt_s
        if (
            isinstance(state_rate_hz, bool)
            or not isinstance(state_rate_hz, (int, float))
            or not math.isfinite(state_rate_hz)
            or not 0.0 < state_rate_hz <= tick_rate_hz * (1 + 1e-9)
        ):
            raise BusConfigError(
                f"state_rate_hz must be within (0, {tick_rate_hz:g}] Hz (at most one sample per "
                f"engine tick), got {state_rate_hz!r}"
            )
        self.engine = engine
        self.state_rate_hz = float(state_rate_hz)
        self.commands_enabled = bool(commands_enabled)
        self.config = bus_config.station_config(zenoh_config)
        if self.commands_enabled:
            bus_config.check_commands(self.config, station)
        self._outbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._state_seq = itertools.count(1)
        self._event_seq = itertools.count(1)
        self._phase = 1.0 - self.state_rate_hz * engine.dt_s  # the first tick after start publishes
        self.samples_published = 0
        self.samples_dropped = 0
        self.errors = 0
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None
        self._state_pub: zenoh.Publisher | None = None
        self._event_pub: zenoh.Publisher | None = None

    # -- lifecycle ------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._session is not None

    @property
    def has_subscribers(self) -> bool:
        """Whether some subscriber matches the state key; samples are encoded only then."""
        publisher = self._state_pub
        return publisher is not None and self._session is not None and _matching(publisher)

    @property
    def backlog(self) -> int:
        """Samples and events handed off and not yet published."""
        return self._outbox.qsize()

    def start(self) -> None:
        """Open the session, declare every key, start publishing.

        Raises:
            BusStartError: the session cannot open (e.g. the listen port is taken).
        """
        if self._session is not None:
            raise RuntimeError(f"station {self.station!r} is already started")
        endpoints = bus_config.describe(bus_config.listen_endpoints(self.config))
        try:
            session = zenoh.open(self.config)
        except zenoh.ZError as exc:
            reason = bus_config.zenoh_reason(exc)
            raise BusStartError(
                f"station {self.station!r} cannot open its session on {endpoints}: {reason}"
            ) from None
        try:
            self._state_pub = session.declare_publisher(
                self.keys.state,
                encoding=_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            self._event_pub = session.declare_publisher(
                self.keys.event,
                encoding=_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA_HIGH,
            )
            self._entities = [
                self._state_pub,
                self._event_pub,
                session.declare_queryable(self.keys.status, self._on_status),
            ]
            if self.commands_enabled:
                self._entities.append(session.declare_queryable(self.keys.cmd, self._on_command))
        except Exception:
            session.close()
            raise
        self._session = session
        self._thread = threading.Thread(
            target=self._publish_loop, name=f"bus-{self.station}", daemon=True
        )
        self._thread.start()
        self.engine.add_listener(self._on_event)
        self.engine.add_observer(self._on_snapshot)
        self._entities.append(session.liveliness().declare_token(self.keys.alive))
        log.info(
            "station %s on the bus: listening on %s, state %g Hz, commands %s",
            self.station,
            endpoints,
            self.state_rate_hz,
            "on" if self.commands_enabled else "off",
        )

    def close(self) -> None:
        """Stop publishing, withdraw the liveliness token and close the session (idempotent)."""
        if self._session is None:
            return
        self.engine.remove_observer(self._on_snapshot)
        self.engine.remove_listener(self._on_event)
        self._outbox.put(_STOP)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for entity in reversed(self._entities):
            with contextlib.suppress(zenoh.ZError):  # already gone with a broken session
                entity.undeclare()
        self._entities = []
        self._session.close()
        self._session = None

    def __enter__(self) -> BusStation:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- engine hooks (engine thread: cheap, never raise, never block) --------------------------
    def _on_snapshot(self, snapshot: Snapshot) -> None:
        try:
            self._phase += self.state_rate_hz * self.engine.dt_s
            if self._phase < 1.0 - 1e-9:
                return
            self._phase = min(self._phase - 1.0, 1.0)
            seq = next(self._state_seq)
            if self._outbox.qsize() >= MAX_BACKLOG:
                self.samples_dropped += 1
                return
            self._outbox.put((_STATE, seq, snapshot))
        except Exception:  # an observer must never take the control loop down
            self._error("state hand-off failed")

    def _on_event(self, event: Event) -> None:
        try:
            self._outbox.put((_EVENT, next(self._event_seq), event))
        except Exception:
            self._error("event hand-off failed")

    def _error(self, what: str) -> None:
        """Count a failure; log the 1st, 2nd, 4th, 8th... so a fault at 1 kHz cannot flood the log."""
        self.errors += 1
        if self.errors & (self.errors - 1) == 0:
            log.exception("%s (%d failures so far)", what, self.errors)

    # -- publisher thread -----------------------------------------------------------------------
    def _publish_loop(self) -> None:
        assert self._state_pub is not None and self._event_pub is not None
        while True:
            item = self._outbox.get()
            if item is _STOP:
                return
            kind, seq, obj = item
            try:
                if kind == _STATE:
                    if _matching(self._state_pub):  # nobody listening: skip the encoding
                        self._state_pub.put(encode(state_payload(obj, seq)))
                        self.samples_published += 1
                else:
                    self._event_pub.put(encode(event_payload(obj, seq, self.station)))
            except Exception:
                self._error(f"publishing {'state' if kind == _STATE else 'event'} {seq} failed")

    # -- queryables (Zenoh threads) -------------------------------------------------------------
    def bus_info(self) -> dict[str, Any]:
        """The bus figures the status answer carries."""
        return {
            "state_rate_hz": self.state_rate_hz,
            "commands_enabled": self.commands_enabled,
            "samples_published": self.samples_published,
            "samples_dropped": self.samples_dropped,
            "backlog": self.backlog,
            "errors": self.errors,
        }

    def status(self) -> dict[str, Any]:
        """What ``rehab/<station>/status`` answers."""
        return status_payload(self.engine, self.station, self.bus_info())

    def _on_status(self, query: zenoh.Query) -> None:
        with query:
            try:
                query.reply(self.keys.status, encode(self.status()), encoding=_JSON)
            except Exception as exc:
                log.exception("status query failed")
                query.reply_err(encode({"error": f"status unavailable: {exc}"}), encoding=_JSON)

    def handle_command(self, payload: bytes) -> dict[str, Any]:
        """Validate and queue one command from the bus; the reply to send back."""
        command, ident = command_for_engine(payload)
        result = self.engine.submit(command, source="bus")
        return command_reply(result.ok, result.error, ident)

    def _on_command(self, query: zenoh.Query) -> None:
        with query:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                reply = self.handle_command(payload)
            except Exception as exc:  # the reply must still go out, and the station live on
                log.exception("command handling failed")
                reply = command_reply(False, f"internal error: {type(exc).__name__}")
            query.reply(self.keys.cmd, encode(reply), encoding=_JSON)
