"""Exercises of the 4-DOF cable-driven exoskeleton (paper 002): request -> plan -> check.

Turns the object ``select_exercise`` takes into a validated :class:`ExercisePlan` (one
rest-to-rest :class:`~sim.control.cable4_trajectory.CubicPath` and its labelled
:class:`ExerciseWindow` stretches) and refuses a plan before anything moves (:func:`check_plan`).
No MuJoCo and no device state: the device (:mod:`sim.devices.cable4`) plans, checks against its
own force-closure workspace and control period, and plays the plan. Numbers and sources:
assets/cable4/README.md ("On the engine", "Exercises").

Exercises (validated before anything moves, DeviceError names the joint, the sample, its time
and the range):

* ``{"segment": "q1"}`` .. ``"q4"``: one of the paper's cubic segments (sec. IV-B, eq. 10-11,
  ``PAPER_SEGMENTS`` verbatim), out and back ``repetitions`` times (1..100, default 1), each
  stroke ``stroke_s`` (0.5..60 s, default 3 s, ``EXPERIMENT_STROKE_S``);
* ``{"segments": ["q1", "q2", ...], "repetitions": n}``: several, one after the other, with a
  cubic transition stroke wherever one segment does not start where the last ended;
* ``{"waypoints_deg": [[q1, q2, q3, q4], ...], "durations_s": [...]}``: rest-to-rest cubics
  through the waypoints (>= 2 of them, one duration 0.5..600 s per stroke);
* ``{"kind": "rest"}``: hold the rest posture with the preload on;
* optional ``joint_signs`` (four of +1/-1, default all +1) for the paper segments: each printed
  angle is multiplied by its joint's sign before it is checked and played, for a sign convention
  that differs from the model's (assets/cable4/README.md: the experiment's q4 0 -> -38 deg is
  elbow flexion, +38 deg in the model's convention, in which Table II's [0, 70] deg is given).

Every exercise begins with ``PRETENSION_S`` at rest (the drives take up their preload); a path
that does not start at rest gets a lead-in stroke from the rest posture (q = 0, the arm
hanging) and one back at the end; both are checked like the rest. The whole path is sampled at
the control period against Table II (``check_trajectory``) and every distinct stroke at
``WORKSPACE_CHECK_DT_S`` against the force-closure workspace (``ForceClosureWorkspace``).
"""

from __future__ import annotations

import bisect
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.control.cable4_cables import ForceClosureWorkspace
from sim.control.cable4_kinematics import N_JOINTS, TABLE_II, check_trajectory
from sim.control.cable4_trajectory import (
    EXPERIMENT_STROKE_S,
    PAPER_SEGMENTS,
    CubicPath,
    ExperimentSegment,
    TrajectoryError,
    experiment_path,
)
from sim.devices.base import DeviceError

PRETENSION_S = 0.5
"""Every exercise starts with this long a hold at rest [s]: the drives, off until start, take
up the 2 N preload (their 5 ms lag) before the first stroke, as a real device pretensions its
cables before it moves the arm."""
WORKSPACE_CHECK_DT_S = 0.02
"""Spacing of the force-closure check along an exercise before it is played [s] (0.5 deg at the
fastest stroke of the paper's experiment)."""

SEGMENT_LABELS: tuple[str, ...] = tuple(f"q{s.joint + 1}" for s in PAPER_SEGMENTS)
"""Names of the paper's segments in ``PAPER_SEGMENTS`` order, "q<j>" for the joint each moves
(what ``segment`` / ``segments`` take)."""
EXPERIMENT_JOINT_SIGNS: tuple[int, ...] = (1, 1, 1, -1)
"""``joint_signs`` that play the experiment's printed segments in the model's convention: the
printed q4 0 -> -38 deg is elbow flexion, +38 deg here (assets/cable4/README.md). q1..q3 are
printed in the model's convention."""
REST_Q = np.zeros(N_JOINTS)
"""The rest posture [rad]: arm hanging (the passive arm's equilibrium with the drives off)."""

_EXERCISE_KEYS = (
    "kind",
    "segment",
    "segments",
    "waypoints_deg",
    "durations_s",
    "repetitions",
    "stroke_s",
    "joint_signs",
)
REST_EXERCISE: dict[str, Any] = {"kind": "rest"}
"""Hold at rest with the preload on (what a device plays when its exercise was refused)."""


@dataclass(frozen=True)
class ExerciseWindow:
    """One labelled stretch of an exercise.

    Attributes:
        label: "q1".."q4" for a paper segment, "waypoints", "pretension", "lead-in to q3",
            "return to rest".
        start_s, end_s: exercise-time bounds [s].
        joint: the joint a paper segment moves (0..3), None otherwise.
        start_deg, end_deg: that joint's planned start and end as played [deg] (None otherwise).
        printed_deg: the paper's printed (start, end) before ``joint_signs`` (None otherwise).
        repetition_s: duration of one repetition within the window [s]: an out-and-back
            stroke pair of a paper segment, the whole pass of a waypoint path; None for
            pretension, lead-ins and the return.
    """

    label: str
    start_s: float
    end_s: float
    joint: int | None = None
    start_deg: float | None = None
    end_deg: float | None = None
    printed_deg: tuple[float, float] | None = None
    repetition_s: float | None = None

    @property
    def is_motion(self) -> bool:
        """True for a paper segment or waypoint path (not pretension, lead-in or return)."""
        return self.label in SEGMENT_LABELS or self.label == "waypoints"


@dataclass(frozen=True, eq=False)
class ExercisePlan:
    """A validated exercise: its path and its labelled windows.

    Attributes:
        path: rest-to-rest cubics, lead-in and return included.
        windows: the labelled stretches, in order.
        exercise: the request it was built from.
    """

    path: CubicPath
    windows: tuple[ExerciseWindow, ...]
    exercise: Mapping[str, Any]

    @property
    def duration_s(self) -> float:
        """Length of the whole exercise [s], pretension, lead-in and return included."""
        return self.path.duration_s


class PathSampler:
    """Position, velocity and acceleration of a ``CubicPath`` at one time, from cached
    coefficients (the same values as its methods, without rebuilding them every tick)."""

    def __init__(self, path: CubicPath) -> None:
        self.starts = path.starts_s
        self.durations = [s.t_f for s in path.segments]
        self.coefficients = [s.coefficients() for s in path.segments]
        self.n = len(self.durations)
        # Python floats for ``at``: per tick, numpy calls on 4-vectors cost more than the sums.
        self._start_list = [float(x) for x in self.starts]
        self._coefficient_lists = [np.asarray(a, dtype=float).tolist() for a in self.coefficients]

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q [rad], qd [rad/s], qdd [rad/s^2] (4,) each at path time ``t`` [s]; held at the
        ends (zero rates before the start and after the end)."""
        i = bisect.bisect_right(self._start_list, t) - 1
        i = min(max(i, 0), self.n - 1)
        a0, _, a2, a3 = self._coefficient_lists[i]
        t_f = self.durations[i]
        s = t - self._start_list[i]
        sc = min(max(s, 0.0), t_f)
        sc3 = sc**3
        # Same operation order as the array form a[0] + a[2] * sc * sc + a[3] * sc**3.
        q = [x0 + x2 * sc * sc + x3 * sc3 for x0, x2, x3 in zip(a0, a2, a3, strict=True)]
        if 0.0 < s < t_f:
            qd = [2.0 * x2 * s + 3.0 * x3 * s * s for x2, x3 in zip(a2, a3, strict=True)]
        else:
            qd = [0.0] * len(q)
        if 0.0 <= s < t_f:
            qdd = [2.0 * x2 + 6.0 * x3 * s for x2, x3 in zip(a2, a3, strict=True)]
        else:
            qdd = [0.0] * len(q)
        return np.array(q), np.array(qd), np.array(qdd)

    def positions(self, times: np.ndarray) -> np.ndarray:
        """Positions at many times [rad] (N, 4), vectorised."""
        idx = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, self.n - 1)
        coef = np.stack(self.coefficients)[idx]  # (N, 4, 4)
        durations = np.asarray(self.durations)[idx]
        s = np.clip(times - self.starts[idx], 0.0, durations)[:, None]
        return coef[:, 0] + coef[:, 2] * s**2 + coef[:, 3] * s**3


def _number(ex: Mapping[str, Any], key: str, default: float, lo: float, hi: float) -> float:
    """``ex[key]`` (``default`` if absent) as a finite float within ``lo``..``hi`` (the key's
    unit); bools are refused although they are ints."""
    value = ex.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DeviceError(f"exercise.{key} must be a number within {lo}..{hi}, got {value!r}")
    if not lo <= value <= hi:
        raise DeviceError(f"exercise.{key} must be within {lo}..{hi}, got {value!r}")
    return float(value)


def _integer(ex: Mapping[str, Any], key: str, default: int, lo: int, hi: int) -> int:
    """``ex[key]`` (``default`` if absent) as an int within ``lo``..``hi``; bools refused."""
    value = ex.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise DeviceError(f"exercise.{key} must be an integer within {lo}..{hi}, got {value!r}")
    return int(value)


def _joint_signs(ex: Mapping[str, Any]) -> tuple[float, ...]:
    """``ex["joint_signs"]`` (default all +1) as four floats of +1.0 / -1.0 [-]."""
    signs = ex.get("joint_signs", [1, 1, 1, 1])
    if (
        not isinstance(signs, (list, tuple))
        or len(signs) != N_JOINTS
        or any(isinstance(s, bool) or s not in (1, -1) for s in signs)
    ):
        raise DeviceError(f"exercise.joint_signs must be four values of 1 or -1, got {signs!r}")
    return tuple(float(s) for s in signs)


def _segment_labels(ex: Mapping[str, Any]) -> list[str]:
    """The paper segments ``ex`` names ("q1".."q4"), from ``segment`` or ``segments`` (1..16)."""
    if "segment" in ex:
        labels = [ex["segment"]]
    else:
        labels = ex["segments"]
        if not isinstance(labels, (list, tuple)) or not 1 <= len(labels) <= 16:
            raise DeviceError(
                f"exercise.segments must be a list of 1..16 of {list(SEGMENT_LABELS)}, got {labels!r}"
            )
    for label in labels:
        if label not in SEGMENT_LABELS:
            raise DeviceError(
                f"exercise segment must be one of {list(SEGMENT_LABELS)}, got {label!r}"
            )
    return list(labels)


def _waypoints(ex: Mapping[str, Any]) -> tuple[np.ndarray, list[float]]:
    """``waypoints_deg`` as joint angles [rad] (N, 4) and ``durations_s`` [s] (N - 1 strokes)."""
    points = ex["waypoints_deg"]
    durations = ex.get("durations_s")
    if not isinstance(points, (list, tuple)) or not 2 <= len(points) <= 1000:
        raise DeviceError(
            "exercise.waypoints_deg must be a list of 2..1000 [q1, q2, q3, q4] in deg"
        )
    rows = []
    for i, p in enumerate(points):
        if (
            not isinstance(p, (list, tuple))
            or len(p) != N_JOINTS
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in p)
            or not all(math.isfinite(x) and -180.0 <= x <= 180.0 for x in p)
        ):
            raise DeviceError(
                f"exercise.waypoints_deg[{i}] must be 4 angles within -180..180 deg, got {p!r}"
            )
        rows.append([math.radians(x) for x in p])
    if not isinstance(durations, (list, tuple)) or len(durations) != len(points) - 1:
        raise DeviceError(
            f"exercise.durations_s must be a list of {len(points) - 1} stroke durations (s)"
        )
    for i, d in enumerate(durations):
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not 0.5 <= d <= 600.0:
            raise DeviceError(f"exercise.durations_s[{i}] must be within 0.5..600 s, got {d!r}")
    return np.array(rows), [float(d) for d in durations]


def plan_exercise(ex: Mapping[str, Any]) -> ExercisePlan:
    """The path and windows of an exercise request (shape checks only, no workspace check).

    Raises:
        DeviceError: naming the bad field and its valid range.
    """
    if not isinstance(ex, Mapping):
        raise DeviceError("exercise must be an object")
    unknown = sorted(set(ex) - set(_EXERCISE_KEYS))
    if unknown:
        # "exercise.<key>" as the other devices name it, so a protocol reports the key's line.
        close = difflib.get_close_matches(unknown[0], _EXERCISE_KEYS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise DeviceError(
            f"exercise.{unknown[0]} is not an exercise field{hint}; valid: {list(_EXERCISE_KEYS)}"
        )
    kind = ex.get("kind", "cubic")
    if kind not in ("cubic", "rest"):
        raise DeviceError(f"exercise.kind must be 'cubic' or 'rest' for cable4, got {kind!r}")
    if kind == "rest":
        if set(ex) != {"kind"}:
            raise DeviceError("exercise kind 'rest' takes no other fields")
        path = CubicPath(np.array([REST_Q, REST_Q]), [PRETENSION_S])
        return ExercisePlan(path, (ExerciseWindow("pretension", 0.0, PRETENSION_S),), dict(ex))
    forms = [k for k in ("segment", "segments", "waypoints_deg") if k in ex]
    if len(forms) != 1:
        raise DeviceError(
            "exercise must give exactly one of 'segment', 'segments' or 'waypoints_deg', "
            f"got {forms or 'none'}"
        )
    stroke = _number(ex, "stroke_s", EXPERIMENT_STROKE_S, 0.5, 60.0)
    # Hold at rest while the drives take up their preload, before the first stroke.
    points: list[np.ndarray] = [REST_Q.copy(), REST_Q.copy()]
    durations: list[float] = [PRETENSION_S]
    windows: list[ExerciseWindow] = [ExerciseWindow("pretension", 0.0, PRETENSION_S)]

    def clock() -> float:
        return float(sum(durations))

    def move_to(q: np.ndarray, label: str) -> None:
        if np.max(np.abs(q - points[-1])) > 1e-9:
            start = clock()
            points.append(np.array(q, dtype=float))
            durations.append(stroke)
            windows.append(ExerciseWindow(label, start, clock()))

    if forms[0] == "waypoints_deg":
        if "joint_signs" in ex or "repetitions" in ex:
            raise DeviceError("exercise.joint_signs and repetitions apply to paper segments only")
        way, stroke_durations = _waypoints(ex)
        move_to(way[0], "lead-in to waypoints")
        start = clock()
        points.extend(way[1:])
        durations.extend(stroke_durations)
        windows.append(ExerciseWindow("waypoints", start, clock(), repetition_s=clock() - start))
    else:
        if "durations_s" in ex:
            raise DeviceError("exercise.durations_s applies to waypoints_deg only")
        repetitions = _integer(ex, "repetitions", 1, 1, 100)
        signs = _joint_signs(ex)
        for label in _segment_labels(ex):
            printed = PAPER_SEGMENTS[SEGMENT_LABELS.index(label)]
            j = printed.joint
            segment = ExperimentSegment(
                j, signs[j] * printed.start_deg + 0.0, signs[j] * printed.end_deg + 0.0, stroke
            )
            path = experiment_path(segment, repetitions)
            move_to(path.segments[0].position(0.0), f"lead-in to {label}")
            start = clock()
            for s in path.segments:
                points.append(np.asarray(s.qf, dtype=float))
                durations.append(s.t_f)
            windows.append(
                ExerciseWindow(
                    label,
                    start,
                    clock(),
                    j,
                    segment.start_deg,
                    segment.end_deg,
                    (printed.start_deg, printed.end_deg),
                    2.0 * stroke,
                )
            )
    move_to(REST_Q, "return to rest")
    try:
        cubic = CubicPath(np.array(points), durations)
    except TrajectoryError as exc:
        raise DeviceError(f"exercise: {exc}") from None
    return ExercisePlan(cubic, tuple(windows), dict(ex))


def completed_repetitions(plan: ExercisePlan, t_s: float) -> int:
    """Repetitions of ``plan`` completed by exercise time ``t_s`` [s], over all its windows."""
    done = 0
    for w in plan.windows:
        if w.repetition_s is None or t_s <= w.start_s:
            continue
        elapsed = min(t_s, w.end_s) - w.start_s
        done += int((elapsed + 1e-9) // w.repetition_s)
    return done


def check_plan(plan: ExercisePlan, workspace: ForceClosureWorkspace, dt_s: float) -> None:
    """Refuse a plan before it moves anything: Table II at every control period, the force-closure
    workspace at ``WORKSPACE_CHECK_DT_S`` on each distinct stroke (repeated strokes pass the same
    poses).

    Raises:
        DeviceError: "exercise refused before motion: <window>: sample k (t = ... s): <why>",
            naming the joint, its value and range for Table II.
    """
    sampler = PathSampler(plan.path)
    times = np.append(np.arange(0.0, plan.duration_s, dt_s), plan.duration_s)
    refusal = check_trajectory(sampler.positions(times), TABLE_II)
    if refusal is not None:
        _refuse(plan, refusal.sample, float(times[refusal.sample]), refusal.message)
    seen: set[tuple[tuple[float, ...], tuple[float, ...], float]] = set()
    for start_s, segment in zip(plan.path.starts_s, plan.path.segments, strict=False):
        key = (segment.q0, segment.qf, segment.t_f)
        if key in seen:
            continue
        seen.add(key)
        local = np.append(np.arange(0.0, segment.t_f, WORKSPACE_CHECK_DT_S), segment.t_f)
        poses = sampler.positions(float(start_s) + local)
        found = check_trajectory(poses, TABLE_II, workspace)
        if found is not None:
            t = float(start_s + local[found.sample])
            _refuse(plan, round(t / dt_s), t, found.message)


def _refuse(plan: ExercisePlan, sample: int, t_s: float, message: str) -> None:
    """Raise the refusal of ``plan`` at control sample ``sample``, exercise time ``t_s`` [s],
    naming the window it falls in (and a paper segment's planned sweep) around ``message``.

    Raises:
        DeviceError: always.
    """
    detail = message.split(": ", 1)[1] if message.startswith("sample ") else message
    window = next((w for w in plan.windows if w.start_s <= t_s <= w.end_s + 1e-9), None)
    label = window.label if window is not None else "exercise"
    context = ""
    if window is not None and window.joint is not None:
        context = (
            f" (segment {label} runs q{window.joint + 1} {window.start_deg:g} -> "
            f"{window.end_deg:g} deg)"
        )
    raise DeviceError(
        f"exercise refused before motion: {label}: sample {sample} (t = {t_s:.3f} s): "
        f"{detail}{context}"
    )
