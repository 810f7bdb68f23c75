"""Therapy sessions: open on Start from idle, close when the device is idle again.

A session is opened by the engine's ``session_started`` event and closed by
``session_stopped`` (Stop) or ``safety_reset`` (Reset after a trip), whichever command source
caused them (console, bus, script). While open, snapshots at ``RECORD_PERIOD_S`` and every
event are written to an MCAP recording (``protocols.recording.McapRecorder``), and the
signals the summary needs are kept while the device runs its exercise (not once the device
reports it finished, ``exercise_finished``: nothing moves then). On close the summary (running
duration, repetitions and the device's metrics, ``console.ui.metrics``) is stored with the
recording's path in the profile store; how it ended names any emergency stop or trip it saw,
whichever way it ended (``reset after emergency stop: <reason>``, ``stop after trip:
<reason>``), and a session whose exercise played to its end before Stop ended ``finished``.
``ended_text`` says it in words for the history and the session notice.

The engine thread only puts references into a queue; a worker thread does the writing, so
a slow disk never delays a control tick.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from array import array
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from console.profiles import ProfileStore, ProfileStoreError, SessionRecord
from console.ui.labels import plain_text
from console.ui.metrics import (
    SAMPLE_RATE_HZ,
    MetricSpec,
    RepetitionCounter,
    metric_specs,
    needed_signals,
    session_metrics,
)
from sim.engine import Engine, Event, Snapshot
from sim.safety import DEADLINE_REASON

try:
    from protocols.recording import McapRecorder
except ImportError:  # recording not part of this build: sessions are stored without one
    McapRecorder = None  # type: ignore[assignment,misc]

log = logging.getLogger(__name__)

ABANDONED_REASON = "server ended without closing it (killed or crashed)"
"""How a session reads that a server left open: its end was never recorded."""

RECORD_PERIOD_S = 1.0 / SAMPLE_RATE_HZ
"""Snapshot period of recordings and metrics [s]: 200 Hz, the Myoshirt paper's logging rate (II-G)."""

SessionListener = Callable[[SessionRecord], None]


@dataclass
class _Open:
    id: int
    started_wall_s: float
    recorder: Any
    specs: tuple[MetricSpec, ...] | None = None
    keep: tuple[str, ...] = ()
    samples: dict[str, array] = field(default_factory=dict)
    running_samples: int = 0
    trip: str | None = None
    estop: bool = False
    """The trip it saw was an emergency stop (not a safety limit)."""
    finished: bool = False
    """The device reported its exercise played to its end while this session ran."""
    repetitions: RepetitionCounter | None = None


AFTER_TRIP = " after trip: "
AFTER_ESTOP = " after emergency stop: "
"""How a stored end names the stop that came first: ``reset after trip: <reason>`` (a safety
limit), ``reset after emergency stop: <reason>``."""


def closing_reason(how: str, trip: str | None, estop: bool = False) -> str:
    """How a session ended, naming the trip it saw if any: ``stop after trip: <reason>``, or
    ``reset after emergency stop: <reason>`` for an emergency stop."""
    if trip is None:
        return how
    return f"{how}{AFTER_ESTOP if estop else AFTER_TRIP}{trip}"


_HOW = {
    "stop": "stopped by the therapist",
    "finished": "finished: the exercise played to its end",
    "reset": "reset by the therapist",
    "shutdown": "the console was shut down",
    ABANDONED_REASON: "the console ended without closing it (killed or crashed); recorded up "
    "to there",
}
"""Each stored way a session ended, in words (``ended_text``)."""
_THEN = {"stop": "then stopped", "reset": "then reset", "finished": "then stopped"}


def ended_text(end_reason: str | None) -> str:
    """What ended a session, as the history shows it, from its stored ``end_reason``: e.g.
    ``Emergency stop pressed in the console by the operator (screen 1); then reset``, ``Safety
    limit: tendon force 310.0 N beyond limit 300.0 N; then reset``, ``Stopped by the
    therapist``, ``Finished: the exercise played to its end``.

    Ends stored before emergency stops were told apart (``reset after trip: emergency stop
    pressed ...``) read as emergency stops too.
    """
    if not end_reason:
        return "not recorded"
    estop = AFTER_ESTOP in end_reason
    how, _, trip = end_reason.partition(AFTER_ESTOP if estop else AFTER_TRIP)
    if not trip:
        text = _HOW.get(end_reason, end_reason)
        return text[0].upper() + text[1:]
    trip = plain_text(trip)
    if estop or trip.startswith("emergency stop"):
        what = trip if trip.startswith("emergency stop") else f"emergency stop: {trip}"
    elif trip.startswith(DEADLINE_REASON) or trip.startswith("non-finite"):
        what = f"safety stop: {trip}"
    else:
        # A reading beyond its limit names the limit: "tendon force 310.0 N beyond limit ...".
        what = f"safety limit: {trip}"
    then = _THEN.get(how) or (
        "then the console was shut down" if how == "shutdown" else f"then {how}"
    )
    return f"{what[0].upper()}{what[1:]}; {then}"


def exercise_finished(signals: Mapping[str, float]) -> bool:
    """True once the device reports its exercise over (``exercise_finished``): the run goes on
    with nothing moving, which is not part of the session's metrics."""
    return signals.get("exercise_finished", 0.0) >= 0.5


class SessionManager:
    """Opens, records and closes sessions of one engine.

    Args:
        engine: the engine whose events drive sessions.
        store: where sessions are stored.
        data_dir: recordings go to ``<data_dir>/recordings/``.
        station: station name stored with each session.
        record: False stores sessions without recordings.
    """

    def __init__(
        self,
        engine: Engine,
        store: ProfileStore,
        data_dir: str | Path,
        station: str,
        record: bool = True,
    ) -> None:
        self.engine = engine
        self.store = store
        self.recordings_dir = Path(data_dir) / "recordings"
        self.station = station
        self.record = record and McapRecorder is not None
        self._queue: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._every = max(1, round(RECORD_PERIOD_S / engine.dt_s))
        self._open: _Open | None = None
        self._listeners: list[SessionListener] = []
        self._open_listeners: list[Callable[[int], None]] = []
        self._thread: threading.Thread | None = None
        self.last_closed: SessionRecord | None = None
        self.end_reason: str | None = None
        """Overrides the reason a Stop closes a session with (e.g. "shutdown")."""

    @property
    def open_session_id(self) -> int | None:
        current = self._open
        return None if current is None else current.id

    def add_listener(self, listener: SessionListener) -> None:
        """Called on the worker thread with each closed session's record."""
        self._listeners.append(listener)

    def add_open_listener(self, listener: Callable[[int], None]) -> None:
        """Called on the worker thread with each new session's id."""
        self._open_listeners.append(listener)

    # -- engine side (engine thread: never block) -----------------------------------------------
    def _on_snapshot(self, snapshot: Snapshot) -> None:
        if snapshot.seq % self._every == 0:
            self._queue.put(("snapshot", snapshot))

    def _on_event(self, event: Event) -> None:
        self._queue.put(("event", event))

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self) -> None:
        """Close what a killed server of this station left open, then follow the engine."""
        abandoned = self.store.close_abandoned_sessions(self.station, ABANDONED_REASON)
        if abandoned:
            log.warning(
                "closed session(s) %s, left open by a server of station %s that did not shut "
                "down (killed or crashed); their recordings are kept up to where they stopped",
                ", ".join(f"#{i}" for i in abandoned),
                self.station,
            )
        self.engine.add_observer(self._on_snapshot)
        self.engine.add_listener(self._on_event)
        self._thread = threading.Thread(target=self._work, name="sessions", daemon=True)
        self._thread.start()

    def close(self, reason: str = "shutdown") -> None:
        """Close any open session (stored with ``reason``) and stop the worker."""
        self.engine.remove_observer(self._on_snapshot)
        self.engine.remove_listener(self._on_event)
        self._queue.put(("close", reason))
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until everything queued so far is processed (for tests and shutdown)."""
        done = threading.Event()
        self._queue.put(("flush", done))
        return done.wait(timeout_s)

    # -- worker --------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            kind, item = self._queue.get()
            try:
                if kind == "snapshot":
                    self._snapshot(item)
                elif kind == "event":
                    self._event(item)
                elif kind == "flush":
                    item.set()
                elif kind == "close":
                    if self._open is not None:
                        self._close(str(item))
                    return
            except Exception:  # a failing disk must not end session bookkeeping
                log.exception("session worker: %s failed", kind)

    def _event(self, event: Event) -> None:
        current = self._open
        if event.kind == "session_started" and current is None:
            self._begin()
            current = self._open
        if current is not None and current.recorder is not None:
            current.recorder.write_event(event)
        if current is None:
            return
        if event.kind == "safety_trip" and current.trip is None:
            current.trip = str(event.data.get("reason"))
            current.estop = event.data.get("state") == "estop"
        elif event.kind == "session_stopped":
            # Stop after the exercise played to its end is how it finishes (a device whose
            # exercise never ends, the Myoshirt's sine, is always stopped).
            how = "finished" if current.finished else "stop"
            self._close(self.end_reason or how)
        elif event.kind == "safety_reset":
            self._close("reset")

    def _snapshot(self, snapshot: Snapshot) -> None:
        current = self._open
        if current is None:
            return
        if current.recorder is not None:
            current.recorder.write_snapshot(snapshot)
        if snapshot.run_state != "running":
            return
        if current.specs is None:
            current.specs = metric_specs(snapshot.device, list(snapshot.signals))
            current.keep = needed_signals(current.specs)
            current.samples = {name: array("d") for name in current.keep}
            current.repetitions = RepetitionCounter()
        signals = snapshot.signals
        assert current.repetitions is not None
        current.repetitions.add(signals)
        if exercise_finished(signals):
            current.finished = True
            return  # the idle tail after the exercise: neither duration nor metrics
        for name in current.keep:
            current.samples[name].append(float(signals.get(name, float("nan"))))
        current.running_samples += 1

    def _begin(self) -> None:
        engine = self.engine
        status = engine.status()
        patient_id = None
        pseudonym = engine.patient.get("pseudonym") if engine.patient else None
        if pseudonym:
            try:
                stored = self.store.find_patient(str(pseudonym)) or self.store.save_patient(
                    engine.patient
                )
                patient_id = stored.id
            except ProfileStoreError as exc:
                log.warning("session without patient: %s", exc)
        recorder = None
        path: Path | None = None
        if self.record:
            path = self._recording_path(status["device"], pseudonym)
            recorder = McapRecorder(path)
        session_id = self.store.open_session(
            patient_id=patient_id,
            device=status["device"],
            mode=status["mode"],
            station=self.station,
            exercise=status.get("exercise", {}),
            mcap_path=None if path is None else str(path),
        )
        self._open = _Open(session_id, time.time(), recorder)
        for listener in list(self._open_listeners):
            listener(session_id)

    def _recording_path(self, device: str, pseudonym: object) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        who = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(pseudonym or "anonymous"))[:40]
        base = self.recordings_dir / f"{stamp}-{self.station}-{device}-{who}"
        path = base.with_suffix(".mcap")
        n = 1
        while path.exists():
            n += 1
            path = base.parent / f"{base.name}-{n}.mcap"
        return path

    def _close(self, how: str) -> None:
        """Store the open session as ended ``how`` (with the trip it saw, if any)."""
        current = self._open
        if current is None:
            return
        self._open = None
        if current.recorder is not None:
            current.recorder.close()
        duration_s = current.running_samples * self._every * self.engine.dt_s
        samples = {k: np.frombuffer(v, dtype=np.float64) for k, v in current.samples.items()}
        metrics = (
            session_metrics(current.specs or (), samples) if current.running_samples >= 2 else {}
        )
        if current.repetitions is not None and current.repetitions.counted:
            metrics["repetitions"] = float(current.repetitions.total)
        record = self.store.close_session(
            current.id,
            duration_s=duration_s,
            metrics=metrics,
            end_reason=closing_reason(how, current.trip, current.estop),
        )
        self.last_closed = record
        for listener in list(self._listeners):
            listener(record)
