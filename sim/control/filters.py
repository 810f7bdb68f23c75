"""Small causal filters the controllers run on measurements (pure, scalar, per tick)."""

from __future__ import annotations

import math


class FilterError(ValueError):
    """A filter parameter outside its valid range."""


class LowPass:
    """First-order low-pass, discretised exactly for a fixed step.

    Args:
        cutoff_hz: -3 dB corner [Hz].
        dt_s: sample period [s].
    """

    def __init__(self, cutoff_hz: float, dt_s: float) -> None:
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0.0):
            raise FilterError(f"cutoff_hz must be a finite number > 0 Hz, got {cutoff_hz}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise FilterError(f"dt_s must be a finite number > 0 s, got {dt_s}")
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
        self.value = 0.0

    def reset(self, value: float = 0.0) -> None:
        """Restart the output at ``value``."""
        self.value = value

    def step(self, x: float) -> float:
        """Filtered value after input ``x`` [unit of x]."""
        self.value += self.alpha * (x - self.value)
        return self.value


class RateEstimator:
    """Derivative of a sampled signal from its new samples, low-pass filtered.

    A sensor that updates slower than the control tick (the 400 Hz IMU in a 1 kHz loop) is
    differentiated only when a new sample arrives, over the true sample interval, so held
    samples do not produce zero-then-spike rates.

    Args:
        cutoff_hz: corner of the low-pass on the raw difference quotient [Hz].
        dt_s: control period at which ``step`` is called [s].
    """

    def __init__(self, cutoff_hz: float, dt_s: float) -> None:
        self.filter = LowPass(cutoff_hz, dt_s)
        self.dt_s = dt_s
        self._last_value: float | None = None
        self._last_time = 0.0
        self._raw = 0.0

    def reset(self) -> None:
        self.filter.reset()
        self._last_value = None
        self._raw = 0.0

    def step(self, value: float, sample_time_s: float) -> float:
        """Rate [unit/s] given the latest sample and the time it was taken."""
        if self._last_value is None:
            self._last_value, self._last_time = value, sample_time_s
        elif sample_time_s > self._last_time:
            self._raw = (value - self._last_value) / (sample_time_s - self._last_time)
            self._last_value, self._last_time = value, sample_time_s
        return self.filter.step(self._raw)
