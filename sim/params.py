"""Declared parameters: type, default, range, unit and description, declared once per device.

A live change never jumps: `RampedValue` moves the value in force towards the requested one at a
bounded rate, so a controller gain or an impedance changed while running produces no step in
commanded effort. The value in force is what snapshots report.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType


class ParamError(ValueError):
    """A parameter name or value that the device does not accept."""


@dataclass(frozen=True)
class ParamSpec:
    """One tunable parameter.

    Attributes:
        name: key used by commands and snapshots (unit suffix in the name, e.g. ``k_shoulder_nm_rad``).
        default: value at start [unit].
        minimum: smallest accepted value [unit].
        maximum: largest accepted value [unit].
        unit: SI unit, for display.
        description: one line for the console and docs.
        ramp_time_s: time a full-range change takes while running [s]; 0 applies at once
            (for values that are not in a feedback path, such as a reference amplitude).
    """

    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    ramp_time_s: float = 1.0

    def __post_init__(self) -> None:
        if not (self.minimum <= self.default <= self.maximum):
            raise ParamError(
                f"{self.name}: default {self.default} outside {self.minimum}..{self.maximum}"
            )

    def validate(self, value: object) -> float:
        """``value`` as float, or ParamError naming the parameter and its range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{self.name} must be a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{self.name} must be finite, got {value}")
        if not (self.minimum <= value <= self.maximum):
            raise ParamError(
                f"{self.name} must be within {self.minimum}..{self.maximum} {self.unit}, got {value}"
            )
        return value


class ParamTable:
    """The parameters of one device with their requested and in-force values."""

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        self.specs: dict[str, ParamSpec] = {s.name: s for s in specs}
        self._target = {name: s.default for name, s in self.specs.items()}
        self._in_force = dict(self._target)
        # Rebuilt by the thread that changes the values (the engine's), never by a reader: a
        # reader on another thread (status, panels) that built it lazily could store a copy
        # taken before the engine's last step, and that stale copy would stay in force.
        self._view: Mapping[str, float] = MappingProxyType(dict(self._in_force))
        self._moving = False

    def validate(self, values: Mapping[str, object]) -> dict[str, float]:
        """Checked copy of ``values``; raises ParamError on the first unknown or bad entry."""
        if not isinstance(values, Mapping) or not values:
            raise ParamError("params must be a non-empty object of name: number")
        checked = {}
        for name, value in values.items():
            spec = self.specs.get(name)
            if spec is None:
                raise ParamError(f"unknown parameter {name!r}; valid: {sorted(self.specs)}")
            checked[name] = spec.validate(value)
        return checked

    def request(self, values: Mapping[str, float], immediately: bool = False) -> None:
        """Set new targets (already validated). ``immediately`` skips the ramp (device stopped)."""
        self._target.update(values)
        if immediately:
            self._in_force.update(values)
            self._view = MappingProxyType(dict(self._in_force))
        self._moving = True

    def advance(self, dt_s: float) -> None:
        """Move every value in force towards its target by at most its ramp rate times ``dt_s``."""
        if not self._moving:
            return
        self._moving = False
        for name, target in self._target.items():
            current = self._in_force[name]
            if current == target:
                continue
            spec = self.specs[name]
            if spec.ramp_time_s <= 0.0:
                self._in_force[name] = target
                continue
            step = (spec.maximum - spec.minimum) / spec.ramp_time_s * dt_s
            delta = target - current
            if abs(delta) <= step:
                self._in_force[name] = target
            else:
                self._in_force[name] = current + math.copysign(step, delta)
                self._moving = True
        self._view = MappingProxyType(dict(self._in_force))

    def __getitem__(self, name: str) -> float:
        return self._in_force[name]

    def in_force(self) -> Mapping[str, float]:
        """Read-only view of the values in force (a new one only after a change, so cheap per tick).

        Safe from any thread: the view is replaced whole, never changed.
        """
        return self._view

    def targets(self) -> dict[str, float]:
        """Copy of the requested values."""
        return dict(self._target)
