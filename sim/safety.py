"""The safety supervisor: the only path from a controller's command to a device's drives.

Every tick the engine hands it the controller's command, the device's safety readings and the
tick's lateness. It returns the command that may reach the drives and the safety status. Trips
latch: once tripped, the output stays off (or holding) until a deliberate reset, and a reset never
re-enables motion by itself: the engine returns to idle and waits for a new start.

Trip categories (docs/safety.md):
- ``torque_off``: drives disabled, zero effort on the tick the trip is detected in (NaN guard,
  force limits, deadline miss on devices that are safe when limp); an e-stop, pressed between
  ticks, from the next tick.
- ``hold``: the device's posture-holding command replaces the controller (used where a limp
  device would let the wearer's arm fall, and the reason does not forbid actuation).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Literal

TripCategory = Literal["torque_off", "hold"]
DEADLINE_REASON = "control tick"
"""How a deadline trip's reason begins ("control tick 7.4 ms late (deadline 5.0 ms)")."""
SafetyState = Literal["ok", "tripped", "estop"]
CommandKind = Literal["effort", "velocity"]


@dataclass(frozen=True)
class ActuatorCommand:
    """What a controller asks of the drives, one entry per actuator.

    Attributes:
        values: effort [N or N m] or velocity [m/s or rad/s] per actuator, by ``kinds``.
        kinds: "effort" (current-controlled drive) or "velocity" (drive's speed loop).
        enabled: False disables the drives (zero effort, speed loop off).
    """

    values: tuple[float, ...]
    kinds: tuple[CommandKind, ...]
    enabled: bool = True


@dataclass(frozen=True)
class SafetyReading:
    """One monitored quantity and its limit.

    Attributes:
        name: reason text stem, e.g. "tendon force".
        value: measured value [SI]; compared by magnitude.
        limit: trip when |value| > limit [same unit].
        unit: for the reason text.
        category: what a trip on it does.
    """

    name: str
    value: float
    limit: float
    unit: str
    category: TripCategory = "torque_off"


@dataclass(frozen=True)
class SafetyLimits:
    """Per-device limits the supervisor enforces on every command.

    Attributes:
        effort_limits: drive limit per actuator [N or N m]; commands beyond are clamped and reported.
        velocity_limits: speed-loop limit per actuator [m/s or rad/s]; clamped and reported.
        deadline_s: a tick later than this trips ``deadline_category`` [s].
        deadline_category: what a deadline miss does on this device.
    """

    effort_limits: tuple[float, ...]
    velocity_limits: tuple[float, ...]
    deadline_s: float = 0.005
    deadline_category: TripCategory = "torque_off"


@dataclass(frozen=True)
class SafetyStatus:
    """Safety state for snapshots and events.

    Attributes:
        state: "ok", "tripped" (any latched trip but the e-stop) or "estop".
        reason: why it tripped, None when ok.
        category: the latched trip's category, None when ok.
        clamped: this tick's command was clamped to a drive limit (reported, not a trip).
    """

    state: SafetyState = "ok"
    reason: str | None = None
    category: TripCategory | None = None
    clamped: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        return self.state == "ok"


OK = SafetyStatus()


def _beyond_text(reading: SafetyReading) -> str:
    """The trip reason of a reading beyond its limit, its value and limit printed with one
    decimal or as many more (up to four) as tell them apart: "132.5 beyond limit 132.5" says
    nothing. The limit takes the value's sign (a reading is compared by magnitude, and
    "-27.6 deg beyond limit 27.5 deg" reads as a contradiction). An empty unit leaves no
    double space."""
    value = reading.value
    limit = math.copysign(reading.limit, value)
    for digits in range(1, 5):
        if f"{value:.{digits}f}" != f"{limit:.{digits}f}":
            break
    unit = f" {reading.unit}" if reading.unit else ""
    return f"{reading.name} {value:.{digits}f}{unit} beyond limit {limit:.{digits}f}{unit}"


class SafetySupervisor:
    """Latched trips, limit clamping and the NaN guard between controller and drives."""

    def __init__(self, actuator_names: tuple[str, ...], limits: SafetyLimits) -> None:
        if not (len(actuator_names) == len(limits.effort_limits) == len(limits.velocity_limits)):
            raise ValueError("one effort and one velocity limit per actuator")
        self.actuator_names = actuator_names
        self.limits = limits
        self._status = OK
        # The e-stop comes from other threads (console, bus) while the engine thread filters a
        # command: each filter decision and the status it reports must be one atomic step, or a
        # tick could report the e-stop beside a command it did not stop, or overwrite the latch.
        self._lock = threading.RLock()
        self._zero = ActuatorCommand(
            values=(0.0,) * len(actuator_names),
            kinds=tuple("effort" for _ in actuator_names),
            enabled=False,
        )

    @property
    def status(self) -> SafetyStatus:
        return self._status

    def estop(self, reason: str = "emergency stop pressed") -> SafetyStatus:
        """Latch the emergency stop; it overrides a latched trip (drives off), whose reason
        it keeps after its own. A second press keeps the first press's reason: what stopped
        the device first is what a reset must answer."""
        with self._lock:
            status = self._status
            if status.state == "estop":
                return status
            if status.state == "tripped":
                reason = f"{reason}; latched before it: {status.reason}"
            self._status = SafetyStatus("estop", reason, "torque_off")
            return self._status

    def trip(self, reason: str, category: TripCategory = "torque_off") -> SafetyStatus:
        """Latch a trip unless one is latched already (the first reason is kept)."""
        with self._lock:
            if self._status.ok:
                self._status = SafetyStatus("tripped", reason, category)
            return self._status

    def carry_latch(self, other: SafetySupervisor) -> SafetyStatus:
        """Latch whatever ``other`` has latched (its state, reason and category), for a
        supervisor that takes over from ``other``; nothing changes if ``other`` is ok."""
        latched = other.status
        with self._lock:
            if not latched.ok and self._status.ok:
                self._status = SafetyStatus(latched.state, latched.reason, latched.category)
            return self._status

    def reset(self) -> SafetyStatus:
        """Clear the latch. Motion does not restart: the engine stays idle until a start."""
        with self._lock:
            self._status = OK
            return self._status

    def filter(
        self,
        command: ActuatorCommand,
        readings: tuple[SafetyReading, ...],
        late_s: float,
        hold_command: ActuatorCommand | None,
    ) -> tuple[ActuatorCommand, SafetyStatus]:
        """The command allowed to reach the drives this tick, and the status.

        Args:
            command: the controller's command.
            readings: the device's monitored quantities (measured, not true state).
            late_s: how late this tick started against its schedule [s].
            hold_command: the device's posture hold, used by ``hold`` trips; None means the
                device has no hold and any trip turns torque off.
        """
        with self._lock:
            if self._status.ok:
                self._check(command, readings, late_s)
            elif self._status.category == "hold":
                self._escalate(readings)
            if not self._status.ok:
                if self._status.category == "hold" and hold_command is not None:
                    return self._clamp(hold_command)
                return self._zero, self._status
            return self._clamp(command)

    def _check(
        self, command: ActuatorCommand, readings: tuple[SafetyReading, ...], late_s: float
    ) -> None:
        for name, value in zip(self.actuator_names, command.values, strict=True):
            if not math.isfinite(value):
                self.trip(f"non-finite command {value} for {name}")
                return
        for reading in readings:
            if not math.isfinite(reading.value):
                self.trip(f"non-finite {reading.name} reading")
                return
            if abs(reading.value) > reading.limit:
                self.trip(_beyond_text(reading), reading.category)
                return
        if late_s > self.limits.deadline_s:
            self.trip(
                f"{DEADLINE_REASON} {late_s * 1e3:.1f} ms late "
                f"(deadline {self.limits.deadline_s * 1e3:.1f} ms)",
                self.limits.deadline_category,
            )

    def _escalate(self, readings: tuple[SafetyReading, ...]) -> None:
        """While holding, a torque-off reading beyond its limit still turns torque off."""
        for reading in readings:
            if reading.category != "torque_off":
                continue
            if not math.isfinite(reading.value) or abs(reading.value) > reading.limit:
                then = (
                    _beyond_text(reading)
                    if math.isfinite(reading.value)
                    else f"non-finite {reading.name} reading"
                )
                self._status = SafetyStatus(
                    "tripped", f"{self._status.reason}; then {then}", "torque_off"
                )
                return

    def _clamp(self, command: ActuatorCommand) -> tuple[ActuatorCommand, SafetyStatus]:
        clamped: list[str] = []
        values = list(command.values)
        for i, kind in enumerate(command.kinds):
            limit = (
                self.limits.effort_limits[i] if kind == "effort" else self.limits.velocity_limits[i]
            )
            if values[i] > limit:
                values[i] = limit
                clamped.append(self.actuator_names[i])
            elif values[i] < -limit:
                values[i] = -limit
                clamped.append(self.actuator_names[i])
        if not clamped:
            if self._status.clamped:
                self._status = SafetyStatus(
                    self._status.state, self._status.reason, self._status.category
                )
            return command, self._status
        status = SafetyStatus(
            self._status.state, self._status.reason, self._status.category, tuple(clamped)
        )
        self._status = status
        return ActuatorCommand(tuple(values), command.kinds, command.enabled), status
