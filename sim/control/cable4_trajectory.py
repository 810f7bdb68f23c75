"""Cubic joint trajectories (paper 002 eq. 10-11) and the paper's experiment segments.

Eq. 10: theta(t) = a0 + a1 t + a2 t^2 + a3 t^3 with zero velocity at both ends. Eq. 11 prints
a0 = 0, which only holds for theta_0 = 0; the boundary condition theta(0) = theta_0 gives
a0 = theta_0 (needed for the q3 segment, which starts at 24 deg), so a0 = theta_0 here:

    a0 = theta_0,  a1 = 0,  a2 = 3 (theta_f - theta_0) / t_f^2,  a3 = -2 (theta_f - theta_0) / t_f^3

Before t = 0 and after t_f the segment holds its end point at rest. The acceleration jumps to
6 (theta_f - theta_0) / t_f^2 at the start (a property of the rest-to-rest cubic).

Experiment (sec. IV-B): the exoskeleton drove a humanoid arm repetitively through four
segments, one joint each, q1 0 -> -28 deg, q2 0 -> -43 deg, q3 24 -> -23 deg, q4 0 -> -38 deg.
The paper gives no durations; every stroke here takes ``EXPERIMENT_STROKE_S`` = 3 s, the shortest
whole number of seconds that keeps the largest segment's peak speed 1.5 |dtheta| / t_f
(47 deg -> 23.5 deg/s) at or below 25 deg/s, a slow passive range-of-motion pace. Joints not
moved by a segment stay at ``home`` (zero unless given). As printed, the q3 and q4 segments leave
Table II (q3 in [0, 45] deg, q4 in [0, 70] deg); ``check_trajectory`` refuses them rather than
this module rewriting the paper's numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim.control.cable4_kinematics import N_JOINTS


class TrajectoryError(ValueError):
    """A trajectory parameter outside its valid range."""


def _vector(name: str, v: float | Sequence[float]) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{name} must be a finite scalar or 1-D vector, got {v!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class CubicSegment:
    """Rest-to-rest cubic from q0 to qf in t_f seconds (eq. 10-11), per joint.

    Attributes:
        q0: start angles [rad], scalar or (n,).
        qf: end angles [rad], same shape as q0.
        t_f: duration [s], 0.05..600.
    """

    q0: tuple[float, ...]
    qf: tuple[float, ...]
    t_f: float

    def __init__(self, q0: float | Sequence[float], qf: float | Sequence[float], t_f: float):
        start, end = _vector("q0", q0), _vector("qf", qf)
        if len(start) != len(end):
            raise TrajectoryError(
                f"q0 and qf must have the same length, got {len(start)}, {len(end)}"
            )
        if not (math.isfinite(t_f) and 0.05 <= t_f <= 600.0):
            raise TrajectoryError(f"t_f must be within 0.05..600 s, got {t_f}")
        object.__setattr__(self, "q0", start)
        object.__setattr__(self, "qf", end)
        object.__setattr__(self, "t_f", float(t_f))

    def coefficients(self) -> np.ndarray:
        """(a0, a1, a2, a3) of eq. 11 per joint, shape (4, n) [rad, rad/s, rad/s^2, rad/s^3]."""
        q0, dq = np.asarray(self.q0), np.asarray(self.qf) - np.asarray(self.q0)
        return np.array([q0, np.zeros_like(q0), 3.0 * dq / self.t_f**2, -2.0 * dq / self.t_f**3])

    def _tau(self, t: float) -> float:
        return min(max(float(t), 0.0), self.t_f)

    def position(self, t: float) -> np.ndarray:
        """theta(t) [rad], (n,)."""
        a = self.coefficients()
        s = self._tau(t)
        return a[0] + a[2] * s**2 + a[3] * s**3

    def velocity(self, t: float) -> np.ndarray:
        """d theta / dt [rad/s], (n,); zero outside (0, t_f)."""
        if not 0.0 < t < self.t_f:
            return np.zeros(len(self.q0))
        a = self.coefficients()
        return 2.0 * a[2] * t + 3.0 * a[3] * t**2

    def acceleration(self, t: float) -> np.ndarray:
        """d^2 theta / dt^2 [rad/s^2], (n,); zero outside [0, t_f)."""
        if not 0.0 <= t < self.t_f:
            return np.zeros(len(self.q0))
        a = self.coefficients()
        return 2.0 * a[2] + 6.0 * a[3] * t

    def peak_speed(self) -> np.ndarray:
        """Largest |velocity| per joint, 1.5 |qf - q0| / t_f at t_f / 2 [rad/s], (n,)."""
        return 1.5 * np.abs(np.asarray(self.qf) - np.asarray(self.q0)) / self.t_f


class CubicPath:
    """Rest-to-rest cubics through waypoints, one after the other.

    Args:
        waypoints: joint angles [rad], (k + 1, n), k >= 1.
        durations_s: duration of each stroke [s], (k,).
    """

    def __init__(
        self, waypoints: np.ndarray | Sequence[Sequence[float]], durations_s: Sequence[float]
    ):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2:
            raise TrajectoryError(f"waypoints must have shape (k+1 >= 2, n), got {w.shape}")
        if len(durations_s) != w.shape[0] - 1:
            raise TrajectoryError(
                f"durations_s must hold {w.shape[0] - 1} values (one per stroke), got {len(durations_s)}"
            )
        self.segments: tuple[CubicSegment, ...] = tuple(
            CubicSegment(w[i], w[i + 1], float(d)) for i, d in enumerate(durations_s)
        )
        self.starts_s = np.concatenate([[0.0], np.cumsum([s.t_f for s in self.segments])])

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return float(self.starts_s[-1])

    def _locate(self, t: float) -> tuple[CubicSegment, float]:
        i = int(np.searchsorted(self.starts_s, t, side="right")) - 1
        i = min(max(i, 0), len(self.segments) - 1)
        return self.segments[i], t - float(self.starts_s[i])

    def position(self, t: float) -> np.ndarray:
        """[rad], (n,)."""
        seg, s = self._locate(t)
        return seg.position(s)

    def velocity(self, t: float) -> np.ndarray:
        """[rad/s], (n,)."""
        seg, s = self._locate(t)
        return seg.velocity(s)

    def acceleration(self, t: float) -> np.ndarray:
        """[rad/s^2], (n,)."""
        seg, s = self._locate(t)
        return seg.acceleration(s)

    def sample(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] (N,) from 0 to the end inclusive and positions [rad] (N, n)."""
        if not (math.isfinite(dt_s) and 1e-5 <= dt_s <= 1.0):
            raise TrajectoryError(f"dt_s must be within 1e-5..1 s, got {dt_s}")
        n = math.floor(self.duration_s / dt_s + 1e-9) + 1
        times = np.arange(n) * dt_s
        if times[-1] < self.duration_s:
            times = np.append(times, self.duration_s)
        return times, np.array([self.position(t) for t in times])


# -- the paper's experiment ---------------------------------------------------------------------

EXPERIMENT_STROKE_S = 3.0
"""Duration of one stroke of an experiment segment [s] (chosen, see the module docstring)."""


@dataclass(frozen=True)
class ExperimentSegment:
    """One joint's cubic of the paper's experiment (sec. IV-B).

    Attributes:
        joint: joint index 0..3 (q1..q4).
        start_deg: theta_0 [deg] as printed.
        end_deg: theta_f [deg] as printed.
        stroke_s: duration of one stroke [s].
    """

    joint: int
    start_deg: float
    end_deg: float
    stroke_s: float = EXPERIMENT_STROKE_S

    def __post_init__(self) -> None:
        if self.joint not in range(N_JOINTS):
            raise TrajectoryError(f"joint must be within 0..{N_JOINTS - 1}, got {self.joint}")
        for name in ("start_deg", "end_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and -180.0 <= v <= 180.0):
                raise TrajectoryError(f"{name} must be within -180..180 deg, got {v}")
        if not (math.isfinite(self.stroke_s) and 0.05 <= self.stroke_s <= 600.0):
            raise TrajectoryError(f"stroke_s must be within 0.05..600 s, got {self.stroke_s}")


PAPER_SEGMENTS: tuple[ExperimentSegment, ...] = (
    ExperimentSegment(0, 0.0, -28.0),
    ExperimentSegment(1, 0.0, -43.0),
    ExperimentSegment(2, 24.0, -23.0),
    ExperimentSegment(3, 0.0, -38.0),
)
"""The four segments of the experiment, verbatim from the paper (q1..q4)."""


def experiment_path(
    segment: ExperimentSegment,
    repetitions: int = 1,
    home_rad: Sequence[float] | None = None,
) -> CubicPath:
    """``segment`` played start -> end -> start, ``repetitions`` times, as a 4-joint path.

    Args:
        segment: which joint and angles.
        repetitions: number of out-and-back cycles, 1..100.
        home_rad: angles of the joints the segment does not move [rad], (4,); default zero.
    """
    if not (isinstance(repetitions, int) and 1 <= repetitions <= 100):
        raise TrajectoryError(f"repetitions must be an int within 1..100, got {repetitions!r}")
    home = np.zeros(N_JOINTS) if home_rad is None else np.asarray(home_rad, dtype=float)
    if home.shape != (N_JOINTS,) or not np.all(np.isfinite(home)):
        raise TrajectoryError(f"home_rad must be {N_JOINTS} finite angles, got {home_rad!r}")
    start, end = home.copy(), home.copy()
    start[segment.joint] = math.radians(segment.start_deg)
    end[segment.joint] = math.radians(segment.end_deg)
    waypoints = [start] + [p for _ in range(repetitions) for p in (end, start)]
    return CubicPath(np.array(waypoints), [segment.stroke_s] * (2 * repetitions))
