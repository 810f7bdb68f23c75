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
