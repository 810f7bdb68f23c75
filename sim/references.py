"""Reference profiles of the Myoshirt protocols (paper 000 eq. 15-18), pure functions of time.

Each profile is a frozen dataclass with ``value(t_s)``, ``rate(t_s)`` and ``accel(t_s)`` where
they matter (the simulated wearer plans its limb dynamics from them), ``duration_s`` and
``repetitions(t_s)`` (cycles completed by then: what a session summary counts), so a protocol,
the console and the tests use the same definition.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field


class ProfileError(ValueError):
    """A reference profile argument outside its valid range."""


@dataclass(frozen=True)
class StepProfile:
    """Square wave with increasing amplitude, eq. 15 [N].

    (sgn(sin(2 pi f t)) + 1) * ceil(t / 8 s) * 7.5 N with f = 0.125 Hz: a 4 s high, 4 s low wave
    whose high level grows by 15 N every period. ``periods`` high/low cycles are played
    (10 reach 150 N, the paper's "forces up to 150 N").
    """

    frequency_hz: float = 0.125
    increment_n: float = 7.5
    periods: int = 10

    @property
    def duration_s(self) -> float:
        return self.periods / self.frequency_hz

    def repetitions(self, t_s: float) -> int:
        """High/low cycles completed by ``t_s`` [s]."""
        return min(self.periods, max(0, math.floor(t_s * self.frequency_hz + 1e-9)))

    def value(self, t_s: float) -> float:
        if t_s <= 0.0 or t_s >= self.duration_s:
            return 0.0
        s = math.sin(2.0 * math.pi * self.frequency_hz * t_s)
        sign = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        return (sign + 1.0) * math.ceil(t_s * self.frequency_hz) * self.increment_n


@dataclass(frozen=True)
class RampProfile:
    """Ramp to 150 N at 50 N/s, hold to 6 s, then 0, eq. 16 [N]; ``tail_s`` of zero after.

    Eq. 16 is max(t, 0) * 50 N/s for t < 3 s; with the defaults the ramp ends exactly at the
    plateau, so the profile is continuous until its drop at 6 s.
    """

    slope_n_s: float = 50.0
    plateau_n: float = 150.0
    hold_until_s: float = 6.0
    tail_s: float = 2.0

    @property
    def duration_s(self) -> float:
        return self.hold_until_s + self.tail_s

    def repetitions(self, t_s: float) -> int:
        """1 once the ramp, plateau and drop have been played (at ``hold_until_s``), else 0."""
        return int(t_s > self.hold_until_s)

    def value(self, t_s: float) -> float:
        ramp_end = self.plateau_n / self.slope_n_s
        if t_s < ramp_end:
            return max(t_s, 0.0) * self.slope_n_s
        if t_s <= self.hold_until_s:
            return self.plateau_n
        return 0.0


@dataclass(frozen=True)
class SineSegment:
    """One frequency of a stepped-sine sweep.

    Attributes:
        frequency_hz: [Hz].
        start_s: when it starts [s].
        end_s: when it ends [s] (whole periods).
    """

    frequency_hz: float
    start_s: float
    end_s: float


def _segments(
    frequencies_hz: tuple[float, ...], periods: int, lead_in_s: float
) -> tuple[SineSegment, ...]:
    out = []
    t = lead_in_s
    for f in frequencies_hz:
        if not (f > 0.0):
            raise ProfileError(f"frequencies_hz entries must be > 0 Hz, got {f}")
        end = t + periods / f
        out.append(SineSegment(f, t, end))
        t = end
    return tuple(out)


@dataclass(frozen=True)
class SineSweep:
    """Stepped sine sweep offset + amplitude * sin(2 pi f (t - t_seg)) over segments.

    Each frequency starts at phase zero and lasts a whole number of periods, so the signal is
    continuous at every change of frequency. Before the first segment (``lead_in_s``) the value
    is the offset, letting the system settle.

    Used for eq. 17 (force: offset = amplitude = 75 N) and eq. 18 (elevation: 50 deg +- 40 deg).
    """

    frequencies_hz: tuple[float, ...]
    offset: float
    amplitude: float
    periods: int = 5
    lead_in_s: float = 2.0
    segments: tuple[SineSegment, ...] = field(init=False)

    def __post_init__(self) -> None:
        if self.periods < 1:
            raise ProfileError(f"periods must be >= 1, got {self.periods}")
        if not (self.lead_in_s >= 0.0):
            raise ProfileError(f"lead_in_s must be >= 0 s, got {self.lead_in_s}")
        segments = _segments(tuple(self.frequencies_hz), self.periods, self.lead_in_s)
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "_starts", [s.start_s for s in self.segments])

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s if self.segments else self.lead_in_s

    def repetitions(self, t_s: float) -> int:
        """Whole periods completed by ``t_s`` [s], over every segment so far."""
        done = 0
        for seg in self.segments:
            if t_s <= seg.start_s:
                break
            done += math.floor((min(t_s, seg.end_s) - seg.start_s) * seg.frequency_hz + 1e-9)
        return done

    def _segment(self, t_s: float) -> SineSegment | None:
        i = bisect.bisect_right(self._starts, t_s) - 1  # type: ignore[attr-defined]
        if i < 0 or t_s >= self.segments[i].end_s:
            return None
        return self.segments[i]

    def value(self, t_s: float) -> float:
        """The profile at ``t_s`` [unit of offset]."""
        seg = self._segment(t_s)
        if seg is None:
            return self.offset
        w = 2.0 * math.pi * seg.frequency_hz
        return self.offset + self.amplitude * math.sin(w * (t_s - seg.start_s))

    def rate(self, t_s: float) -> float:
        """First time derivative [unit/s]; 0 outside the segments."""
        seg = self._segment(t_s)
        if seg is None:
            return 0.0
        w = 2.0 * math.pi * seg.frequency_hz
        return self.amplitude * w * math.cos(w * (t_s - seg.start_s))

    def accel(self, t_s: float) -> float:
        """Second time derivative [unit/s^2]; 0 outside the segments.

        Every segment starts and ends at phase zero, where the sine's second derivative is zero,
        so the acceleration is continuous at every change of frequency (the rate is not).
        """
        seg = self._segment(t_s)
        if seg is None:
            return 0.0
        w = 2.0 * math.pi * seg.frequency_hz
        return -self.amplitude * w * w * math.sin(w * (t_s - seg.start_s))

    def kinematics(self, t_s: float) -> tuple[float, float, float]:
        """(value, rate, accel) at ``t_s`` in one segment look-up, for per-tick callers."""
        seg = self._segment(t_s)
        if seg is None:
            return self.offset, 0.0, 0.0
        w = 2.0 * math.pi * seg.frequency_hz
        phase = w * (t_s - seg.start_s)
        s = self.amplitude * math.sin(phase)
        return self.offset + s, self.amplitude * w * math.cos(phase), -w * w * s


def force_sine_sweep(frequencies_hz: tuple[float, ...], periods: int = 5) -> SineSweep:
    """Eq. 17: (1 + sin(2 pi f t)) * 75 N."""
    return SineSweep(frequencies_hz, offset=75.0, amplitude=75.0, periods=periods)


def elevation_sweep(
    frequencies_hz: tuple[float, ...], periods: int = 5, lead_in_s: float = 3.0
) -> SineSweep:
    """Eq. 18: 50 deg + 40 deg sin(2 pi f t) [rad]."""
    return SineSweep(
        frequencies_hz,
        offset=math.radians(50.0),
        amplitude=math.radians(40.0),
        periods=periods,
        lead_in_s=lead_in_s,
    )
