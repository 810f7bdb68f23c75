"""The fixed-rate simulation loop, its command entry point and its observers.

One tick: apply pending commands -> sense -> simulated wearer -> controller -> safety supervisor
-> actuate -> physics -> snapshot to observers. The same ``tick`` runs paced to real time
(``run(realtime=True)``, the console) or as fast as possible (protocols, tests).

Thread safety: ``submit`` may be called from any thread. It validates the command's shape and
its fit to the present state at once (so the caller gets a reason), queues it, and the loop
applies it at the start of the next tick, re-checking the state then. Observers run on the loop's
thread and must be quick (decimate, copy, hand off).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from sim.commands import Command, CommandError, parse_command, usable_id
from sim.device_settings import DeviceSettings, restore_settings, settings_of
from sim.devices.base import Device, DeviceError
from sim.params import ParamError
from sim.safety import SafetyStatus, SafetySupervisor

RunState = Literal["idle", "running", "paused"]

SCHEMA_VERSION = 1
CLAMP_EVENT_INTERVAL_S = 1.0
"""Shortest simulated time between two ``drive_limit`` events of one actuator [s]."""
MAX_CATCH_UP_S = 0.1
"""How far a real-time loop may fall behind its schedule before it gives the lost time up [s]:
within it the loop ticks back to back to catch up (the live view sees a short burst); beyond
it the schedule is re-anchored and a ``behind_real_time`` event says how much was lost."""
BEHIND_EVENT_INTERVAL_S = 5.0
"""Shortest wall-clock time between two ``behind_real_time`` events [s]."""
REAL_TIME_WINDOW_S = 2.0
"""Wall-clock window over which the real-time factor is measured [s]."""


@dataclass(frozen=True)
class Snapshot:
    """Immutable record of one tick.

    Attributes:
        seq: tick counter since the engine was made (+1 per tick).
        t_s: simulation time at the end of the tick [s].
        wall_ns: wall clock when the snapshot was made [ns].
        device, mode, controller, run_state: what ran.
        safety: supervisor status after this tick.
        actuators: effort each drive applied after the supervisor [N or N m].
        signals: the device's named signals (units in names).
        params: parameter values in force.
        qpos: generalized positions for drawing (a read-only copy).
    """

    seq: int
    t_s: float
    wall_ns: int
    device: str
    mode: str
    controller: str
    run_state: RunState
    safety: SafetyStatus
    actuators: Mapping[str, float]
    signals: Mapping[str, float]
    params: Mapping[str, float]
    qpos: np.ndarray


@dataclass(frozen=True)
class Event:
    """Something that happened: a command taken or refused, a trip, a mode change."""

    kind: str
    t_s: float
    data: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CommandResult:
    ok: bool
    error: str | None = None


Observer = Callable[[Snapshot], None]
EventListener = Callable[[Event], None]
DeviceFactory = Callable[[str], Device]


class Engine:
    """Owns one device and runs its loop.

    Args:
        device: the device to run.
        seed: seed of every random element (sensor noise, wearer).
        device_factory: builds a device by name, for ``select_device``; None disables switching.
    """

    def __init__(
        self, device: Device, seed: int = 0, device_factory: DeviceFactory | None = None
    ) -> None:
        self.seed = seed
        self._factory = device_factory
        self._lock = threading.Lock()
        """Held while a command is checked against the engine's state."""
        self._queue_lock = threading.Lock()
        """Held only to queue or take commands (never while checking one)."""
        self._pending: collections.deque[Command] = collections.deque()
        self._observers: list[Observer] = []
        self._listeners: list[EventListener] = []
        self._stop_loop = threading.Event()
        self._thread: threading.Thread | None = None
        self.seq = 0
        self.run_state: RunState = "idle"
        self.patient: dict[str, Any] = {}
        self._left_settings: dict[str, DeviceSettings] = {}
        """Each device's settings when it was last switched away from, by device name."""
        self.last_snapshot: Snapshot | None = None
        self.real_time_factor: float | None = None
        """Simulated over wall-clock time in the last ``REAL_TIME_WINDOW_S`` of a real-time
        loop (1.0 while it keeps its schedule, below 1 when the computer cannot keep up);
        None outside one."""
        self.behind_s = 0.0
        """How far behind its schedule the real-time loop started the last tick [s]."""
        self.response_s = 0.0
        """CPU time this engine's thread spent sensing and computing the last timed tick's
        command [s], what the supervisor's deadline sees (with any injected lateness)."""
        self._install(device)

    # -- set-up --------------------------------------------------------------------------------
    def _carry_patient_over(self) -> None:
        """Put the patient on a newly selected device, or say that it runs its default person.

        Without it the new device simulated its default wearer while the console and the
        sessions still named the patient. A profile the device refuses (e.g. a left arm on a
        right-arm exoskeleton) leaves the default wearer, and ``patient_changed`` says why.
        """
        if not self.patient:
            return
        try:
            self._put_on(self.patient)
        except ValueError as exc:  # DeviceError, PatientError
            self.patient = {}
            self._emit("patient_changed", patient={}, reason=f"{exc}; default profile in use")

    def _put_on(self, patient: Mapping[str, Any]) -> None:
        """The device wears ``patient`` from its start posture; raises what the device refuses."""
        self.device.set_patient(patient)
        self.device.reset(self.seed)
        self.patient = dict(patient)
        self._emit("patient_changed", patient=self.patient)

    def _restore_settings(self) -> dict[str, Any]:
        """Give a device selected again the settings it was left with; the event's data.

        A therapist who switches away and back finds mode, parameters and exercise as they
        were (in this server run), and the event says so, rather than the device's defaults
        in silence. Nothing to restore gives ``{}``.
        """
        left = self._left_settings.get(self.device.name)
        if left is None:
            return {}
        restored = restore_settings(self.device, left)
        return {"restored": restored} if restored else {}

    def _install(self, device: Device) -> None:
        self.device = device
        self.device.reset(self.seed)
        self.supervisor = SafetySupervisor(device.actuator_names, device.limits)
        self.t_s = 0.0
        self.dt_s = device.control_dt_s
        self._clamp_reported_s: dict[str, float] = {}
        self._exercise_end_reported = False

    def add_observer(self, observer: Observer) -> None:
        self._observers.append(observer)

    def remove_observer(self, observer: Observer) -> None:
        if observer in self._observers:
            self._observers.remove(observer)

    def add_listener(self, listener: EventListener) -> None:
        self._listeners.append(listener)

    def remove_listener(self, listener: EventListener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def _emit(self, kind: str, **data: Any) -> None:
        event = Event(kind, self.t_s, MappingProxyType(data))
        for listener in list(self._listeners):
            listener(event)

    # -- commands ------------------------------------------------------------------------------
    def refusal(self, raw: object) -> str | None:
        """Why ``raw`` would be refused now, or None: ``submit``'s checks, nothing queued or
        emitted (for a console that asks before it sends)."""
        try:
            command = raw if isinstance(raw, Command) else parse_command(raw, "check")
            with self._lock:
                self._check_state(command)
        except (CommandError, DeviceError, ParamError) as exc:
            return str(exc)
        return None

    def submit(self, raw: object, source: str = "api") -> CommandResult:
        """Validate and queue a command (JSON text, bytes, mapping or Command)."""
        try:
            command = raw if isinstance(raw, Command) else parse_command(raw, source)
            if command.op == "estop":
                # Latch now, without waiting for the engine's lock (held while the engine
                # checks a command, which may take long, such as planning a path): the next
                # tick's supervisor output is zero whatever else is queued, and the sender is
                # answered at once. An e-stop fits every state, so there is nothing to check.
                self.supervisor.estop(str(command.args.get("reason", "emergency stop pressed")))
            else:
                with self._lock:
                    self._check_state(command)
            with self._queue_lock:
                self._pending.append(command)
        except (CommandError, DeviceError, ParamError) as exc:
            tag = raw.id if isinstance(raw, Command) else _id_of(raw)
            self._emit(
                "command_rejected",
                op=getattr(raw, "op", None) or _op_of(raw),
                reason=str(exc),
                source=source,
                **({} if tag is None else {"id": tag}),
            )
            return CommandResult(False, str(exc))
        return CommandResult(True)

    def _check_state(self, command: Command) -> None:
        """Raise CommandError if ``command`` does not fit the present state; validate values."""
        op, args, device = command.op, command.args, self.device
        safety = self.supervisor.status
        if op == "start":
            if not safety.ok:
                raise CommandError(
                    f"start refused: safety {safety.state} ({safety.reason}); reset first"
                )
            if self.run_state == "running":
                raise CommandError("start refused: already running")
            refusal = device.start_refusal()
            if refusal is not None:
                raise CommandError(f"start refused: {refusal}")
        elif op == "pause" and self.run_state != "running":
            # A latched stop paused the session: say so, not just "paused".
            why = f"state {self.run_state}"
            if not safety.ok:
                why = "emergency stop latched" if safety.state == "estop" else "stopped by safety"
            raise CommandError(f"pause refused: not running ({why})")
        elif op == "reset":
            if args.get("confirm") is False:
                # A client that says it has not confirmed must not clear a latched stop.
                raise CommandError("reset refused: not confirmed (confirm is false)")
            if self.run_state == "running" and safety.ok:
                raise CommandError("reset refused: running; stop first")
        elif op == "select_device":
            if self.run_state != "idle":
                raise CommandError(f"device change refused: device is {self.run_state}; stop first")
            if self._factory is None:
                raise CommandError("device change refused: this engine runs a fixed device")
            if not safety.ok:
                # A new device comes with a new supervisor: switching would clear the latch
                # without the deliberate reset it asks for.
                raise CommandError(
                    f"device change refused: safety {safety.state} ({safety.reason}); reset first"
                )
        elif op == "set_patient":
            if self.run_state != "idle":
                raise CommandError(
                    f"patient change refused: device is {self.run_state}; stop first"
                )
            device.validate_patient(args["patient"])
        elif op == "set_mode":
            if args["mode"] not in device.modes:
                raise CommandError(
                    f"set_mode: mode must be one of {list(device.modes)}, got {args['mode']!r}"
                )
            refusal = device.mode_refusal(args["mode"]) if self.run_state != "idle" else None
            if refusal is not None:
                raise CommandError(f"mode change refused: {refusal}")
        elif op == "set_params":
            device.params.validate(args["params"])
        elif op == "select_exercise":
            if self.run_state == "running":
                raise CommandError("exercise change refused: running; pause or stop first")
            device.validate_exercise(args["exercise"])

    def _apply_pending(self) -> None:
        with self._queue_lock:
            commands = list(self._pending)
            self._pending.clear()
        for command in commands:
            try:
                with self._lock:
                    self._check_state(command)
                self._apply(command)
            except (CommandError, DeviceError, ParamError) as exc:
                self._emit(
                    "command_rejected",
                    op=command.op,
                    reason=str(exc),
                    source=command.source,
                    **_tag_of(command),
                )
                continue
            self._emit(
                "command_accepted",
                op=command.op,
                source=command.source,
                args=dict(command.args),
                **_tag_of(command),
            )

    def _apply(self, command: Command) -> None:
        op, args, device = command.op, command.args, self.device
        if op == "start":
            previous = self.run_state
            if previous == "idle":
                device.begin_session()
            device.activate()
            self.run_state = "running"
            self._emit("session_started" if previous == "idle" else "resumed")
        elif op == "pause":
            device.pause()
            self.run_state = "paused"
            self._emit("paused")
        elif op == "stop":
            device.deactivate()
            was = self.run_state
            self.run_state = "idle"
            if was != "idle":
                self._emit("session_stopped")
        elif op == "estop":
            device.deactivate()
            self.supervisor.estop(str(args.get("reason", "emergency stop pressed")))
            if self.run_state == "running":
                self.run_state = "paused"
            status = self.supervisor.status
            self._emit("safety_trip", state="estop", reason=status.reason, category=status.category)
        elif op == "reset":
            device.deactivate()
            self.supervisor.reset()
            was = self.run_state
            self.run_state = "idle"
            self._emit("safety_reset")
            if was != "idle":
                # A reset after a trip ends the session as Stop does; a client tracking
                # sessions by their events must see it end.
                self._emit("session_stopped")
        elif op == "set_mode":
            if self.run_state == "running":
                device.deactivate()
                device.set_mode(args["mode"])
                device.activate()
            else:
                device.set_mode(args["mode"])
            self._emit("mode_changed", mode=device.mode)
        elif op == "set_params":
            device.params.request(
                device.params.validate(args["params"]), immediately=self.run_state == "idle"
            )
        elif op == "select_exercise":
            device.select_exercise(args["exercise"])
        elif op == "set_patient":
            self._put_on(args["patient"])
        elif op == "select_device":
            assert self._factory is not None
            outgoing = self.supervisor
            self._left_settings[device.name] = settings_of(device)
            self._install(self._factory(args["device"]))
            # An emergency stop pressed while the new device was being built latched the old
            # supervisor; the new one must not start out cleared.
            self.supervisor.carry_latch(outgoing)
            restored = self._restore_settings()
            self._emit("device_changed", device=self.device.name, **restored)
            self._carry_patient_over()

    # -- the loop --------------------------------------------------------------------------------
    def tick(self, late_s: float = 0.0, timed: bool = False) -> Snapshot:
        """Run one control period and return its snapshot.

        The supervisor's deadline sees ``late_s`` and, in a ``timed`` tick (the real-time
        loop's), the tick's response time: the CPU time this thread spends sensing and
        computing the command (``response_s``; the simulated wearer and the physics are the
        plant, not the controller). CPU time, not wall time: in simulation nothing moves while
        the host makes the loop wait, the plant waits with it, so a busy computer slows the
        simulation down (``run`` reports it) but is no timing fault of the device; a
        controller whose own computation outgrows the deadline is. Untimed ticks (protocols,
        tests, anything run faster than real time) never trip on it, so that their results do
        not depend on the computer.

        Args:
            late_s: a delay of this tick's command beyond its computation [s], for a caller
                emulating a late tick (tests, fault training).
            timed: count the response time towards the deadline.

        Both count only while a session runs: idle or paused, no controller acts on time
        (the drives are off or hold a posture), and a trip there would only latch a reset (or,
        where the deadline's reaction is a hold, energise a limp robot).
        """
        self._apply_pending()
        device = self.device
        running = self.run_state == "running"
        if timed:
            sensing = time.thread_time()
            device.sense(self.t_s)
            response = time.thread_time() - sensing
            device.drive_wearer(self.t_s)
            computing = time.thread_time()
            command = device.control(self.t_s, running)
            self.response_s = response + time.thread_time() - computing
        else:  # untimed: nothing here may depend on the computer it runs on
            device.sense(self.t_s)
            device.drive_wearer(self.t_s)
            command = device.control(self.t_s, running)
        late = late_s + (self.response_s if timed else 0.0)
        was_ok = self.supervisor.status.ok
        was_category = self.supervisor.status.category
        gated, status = self.supervisor.filter(
            command, device.safety_readings(), late if running else 0.0, device.hold_command()
        )
        if was_ok and not status.ok:
            device.deactivate()
            if self.run_state == "running":
                self.run_state = "paused"
            self._emit(
                "safety_trip", state=status.state, reason=status.reason, category=status.category
            )
        elif was_category == "hold" and status.category == "torque_off":
            self._emit(
                "safety_trip", state=status.state, reason=status.reason, category=status.category
            )
        if status.clamped:
            self._report_clamps(status.clamped, gated.kinds)
        device.actuate(gated)
        device.advance()
        self.t_s += self.dt_s
        self.seq += 1
        qpos = device.qpos()
        qpos.flags.writeable = False
        snapshot = Snapshot(
            seq=self.seq,
            t_s=self.t_s,
            wall_ns=time.time_ns(),
            device=device.name,
            mode=device.mode,
            controller=device.controller_name,
            run_state=self.run_state,
            safety=status,
            actuators=dict(zip(device.actuator_names, device.applied_efforts(), strict=True)),
            signals=device.signals(),
            params=device.params.in_force(),
            qpos=qpos,
        )
        # Ramped parameters move only after the snapshot, so that the values it reports (and
        # the device's signals) are the ones this tick's control and physics used.
        device.params.advance(self.dt_s)
        self.last_snapshot = snapshot
        self._report_exercise_end(snapshot)
        for observer in self._observers:
            observer(snapshot)
        return snapshot

    def _report_exercise_end(self, snapshot: Snapshot) -> None:
        """An ``exercise_finished`` event once, when the device's ``exercise_finished`` signal
        turns on in a running session (the device then holds its last posture until Stop)."""
        finished = snapshot.signals.get("exercise_finished", 0.0) >= 0.5
        if finished and not self._exercise_end_reported and self.run_state == "running":
            self._emit("exercise_finished", exercise_time_s=snapshot.signals.get("exercise_time_s"))
        self._exercise_end_reported = finished

    def _report_clamps(self, clamped: tuple[str, ...], kinds: tuple[str, ...]) -> None:
        """A ``drive_limit`` event for actuators clamped now and not reported in the last second.

        The clamp itself acts every tick; the event says it began, at most once a second per
        actuator, so a command that hovers at a limit does not flood the event stream.
        """
        fresh = [
            name
            for name in clamped
            if self.t_s - self._clamp_reported_s.get(name, -math.inf) >= CLAMP_EVENT_INTERVAL_S
        ]
        if not fresh:
            return
        names, limits = self.device.actuator_names, self.device.limits
        details = []
        for name in fresh:
            self._clamp_reported_s[name] = self.t_s
            i = names.index(name)
            kind = kinds[i]
            limit = limits.effort_limits[i] if kind == "effort" else limits.velocity_limits[i]
            details.append({"actuator": name, "kind": kind, "limit": limit})
        self._emit("drive_limit", clamped=details)

    def run(
        self, duration_s: float | None = None, realtime: bool = False, spin_s: float = 0.001
    ) -> None:
        """Tick for ``duration_s`` of simulated time (forever if None) or until ``stop_loop``.

        With ``realtime`` the loop sleeps to its schedule. Behind it (the computer busy), it
        ticks back to back to catch up, up to ``MAX_CATCH_UP_S``; beyond that it gives the lost
        time up, re-anchors the schedule and emits ``behind_real_time`` (data: ``behind_s``, the
        time given up, and ``real_time_factor``), at most every ``BEHIND_EVENT_INTERVAL_S``.
        ``real_time_factor`` follows the loop's pace. The simulation itself is the same at any
        pace: the plant waits while the loop waits.
        """
        self._stop_loop.clear()
        n_ticks = None if duration_s is None else round(duration_s / self.dt_s)
        done = 0
        start = time.perf_counter()
        meter = _RealTimeMeter(start, self.t_s) if realtime else None
        given_up = 0.0
        reported = -math.inf
        while not self._stop_loop.is_set() and (n_ticks is None or done < n_ticks):
            if meter is not None:
                due = start + done * self.dt_s
                now = time.perf_counter()
                if now < due:
                    _sleep_until(due, spin_s)
                    now = time.perf_counter()
                behind = self.behind_s = now - due
                if behind > MAX_CATCH_UP_S:
                    start = now - done * self.dt_s
                    given_up += behind
                self.real_time_factor = meter.update(now, self.t_s)
                if given_up > 0.0 and now - reported >= BEHIND_EVENT_INTERVAL_S:
                    reported = now
                    self._emit(
                        "behind_real_time",
                        behind_s=given_up,
                        real_time_factor=self.real_time_factor,
                    )
                    given_up = 0.0
            device = self.device
            self.tick(timed=meter is not None)
            done += 1
            if self.device is not device:
                # Building the new device took this tick long; that is no lost simulation
                # time (the new device starts at t = 0), so the schedule restarts from here
                # instead of reporting the build as the loop falling behind.
                start = time.perf_counter() - done * self.dt_s
        self.real_time_factor = None

    def start_thread(self, realtime: bool = True, spin_s: float = 0.001) -> None:
        """Run the loop on a background thread named "engine"."""
        self._thread = threading.Thread(
            target=self.run,
            kwargs={"realtime": realtime, "spin_s": spin_s},
            daemon=True,
            name="engine",
        )
        self._thread.start()

    @property
    def loop_thread_id(self) -> int | None:
        """The OS thread id of the loop started by ``start_thread`` (None if not running)."""
        return None if self._thread is None else self._thread.native_id

    def stop_loop(self) -> None:
        """End ``run`` after the present tick and join its thread."""
        self._stop_loop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def status(self) -> dict[str, Any]:
        """What the status query answers."""
        device = self.device
        return {
            "schema_version": SCHEMA_VERSION,
            "device": device.name,
            "modes": list(device.modes),
            "mode": device.mode,
            "controller": device.controller_name,
            "run_state": self.run_state,
            "t": self.t_s,
            "params": dict(device.params.in_force()),
            "param_targets": device.params.targets(),
            "param_specs": {
                spec.name: {
                    "minimum": spec.minimum,
                    "maximum": spec.maximum,
                    "default": spec.default,
                    "unit": spec.unit,
                    "description": spec.description,
                    "ramp_time_s": spec.ramp_time_s,
                }
                for spec in device.params.specs.values()
            },
            "patient": self.patient,
            "safety": {
                "state": self.supervisor.status.state,
                "reason": self.supervisor.status.reason,
                "category": self.supervisor.status.category,
            },
            "real_time_factor": self.real_time_factor,
            # A client tells a stalled engine from a quiet one by these: the status is
            # answered off the engine's thread, so it comes even when no tick does.
            "seq": self.seq,
            "last_tick_wall_ns": None if self.last_snapshot is None else self.last_snapshot.wall_ns,
            **device.status_extra(),
        }


class _RealTimeMeter:
    """Simulated over wall-clock time over the last ``REAL_TIME_WINDOW_S`` of a loop."""

    def __init__(self, wall_s: float, sim_s: float) -> None:
        self._marks: collections.deque[tuple[float, float]] = collections.deque([(wall_s, sim_s)])
        self._factor = 1.0

    def update(self, wall_s: float, sim_s: float) -> float:
        """Add a sample every tenth of the window; the factor over the window so far."""
        if sim_s < self._marks[-1][1]:
            # The simulated clock restarted (a new device): its time before is no measure of
            # the pace now, and differencing across the restart gave a negative factor.
            self._marks.clear()
            self._marks.append((wall_s, sim_s))
            return self._factor
        if wall_s - self._marks[-1][0] >= 0.1 * REAL_TIME_WINDOW_S:
            self._marks.append((wall_s, sim_s))
            while len(self._marks) > 2 and wall_s - self._marks[1][0] >= REAL_TIME_WINDOW_S:
                self._marks.popleft()
            wall0, sim0 = self._marks[0]
            if wall_s > wall0:
                self._factor = (sim_s - sim0) / (wall_s - wall0)
        return self._factor


def _op_of(raw: object) -> str | None:
    if isinstance(raw, Mapping):
        op = raw.get("op")
        return op if isinstance(op, str) else None
    return None


def _id_of(raw: object) -> str | int | None:
    """The usable ``id`` of a command given as a mapping (text and bytes are not parsed
    twice; the bus echoes their ``id`` in its reply)."""
    return usable_id(raw.get("id")) if isinstance(raw, Mapping) else None


def _tag_of(command: Command) -> dict[str, str | int]:
    """The ``id`` field of a command's events: present only when the sender tagged it."""
    return {} if command.id is None else {"id": command.id}


def _sleep_until(due: float, spin_s: float) -> None:
    """Sleep coarsely, then spin the last fraction of a millisecond for a tight schedule.

    The spin yields the interpreter lock on every turn (``time.sleep(0)``), so observer threads
    (the bus publisher, the console) run within microseconds instead of waiting for Python's
    5 ms thread-switch interval.
    """
    remaining = due - time.perf_counter()
    if remaining > spin_s:
        time.sleep(remaining - spin_s)
    while time.perf_counter() < due:
        time.sleep(0)
