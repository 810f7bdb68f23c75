"""RAUPEX exercises: the wearer's random intention, and parsing an exercise request into a plan.

The device's ``select_exercise`` takes one of (:func:`plan_exercise` validates it and raises
:class:`~sim.devices.base.DeviceError` naming the field):

* ``{"name": "Ex_13"}`` or ``{"complexity": 1, "speed": 3}`` (``"kind": "Ex"`` optional, the
  console's form): one state-machine exercise Ex_ij from assets/raupex/exercises.toml;
* ``{"sequence": ["Ex_32", "Ex_22", "Ex_13"]}``: several, played back to back (a participant's
  list of Table 4);
* ``{"kind": "random"}``: the wearer's random sinusoid-like intention (:class:`RandomIntention`)
  with optional ``speed_min_rad_s``, ``speed_max_rad_s`` (peak joint speed range, default
  1.2..2.0 rad/s after sec. 4.3), ``rest_s`` (pause at rest between repetitions, default 1 s) and
  ``seed`` (integer >= 0; default: drawn from the device's seed at reset). The state-machine
  exercise of the active mode stays what it was (default Ex_11).

Common optional fields: ``repetitions`` (1..100; Ex_ij default from the file, 3; random 6, sec.
4.3), ``relaxed`` (bool, default false).

The result is an :class:`ExercisePlan`; :func:`fsm_duration_s` is a state-machine exercise's
nominal duration from its ramps. Everything here is pure: the device keeps which plan is
selected and how far it has run. The exercises themselves (the library file, the state machine
that plays one) are the controller's, :mod:`sim.control.raupex_exercises`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sim.control.raupex_exercises import (
    COMPLEXITY_LEVELS,
    SPEED_LEVELS,
    Exercise,
    ExerciseLibrary,
)
from sim.devices.base import DeviceError


# --- the wearer's intention --------------------------------------------------------------------
@dataclass(frozen=True)
class JointMove:
    """One raised-cosine excursion of a joint from rest and back: A (1 - cos(2 pi tau / T)) / 2.

    Attributes:
        delay_s: start after the repetition's start [s].
        period_s: duration T [s]; the peak rate is pi A / T.
        amplitude_rad: peak angle A [rad].
    """

    delay_s: float
    period_s: float
    amplitude_rad: float


@dataclass(frozen=True)
class RandomIntention:
    """The wearer's own random sinusoid-like movement in the passive test (sec. 4.3).

    Each repetition moves shoulder and elbow from rest (0, 0) through a raised cosine each, with
    random peak angle and peak speed, the elbow starting a random fraction of the shoulder's
    period later; a rest follows. The movement is continuous in angle and rate (the sinusoid's
    shape), and stays inside the ranges of ``amplitude_range_deg``, which keep at least 25 deg
    from every end stop.

    Attributes:
        moves: per repetition, (shoulder, elbow) moves.
        starts_s: start of each repetition [s].
        rest_s: rest after each repetition [s].
    """

    moves: tuple[tuple[JointMove, JointMove], ...]
    starts_s: tuple[float, ...]
    rest_s: float

    amplitude_range_deg: ClassVar[tuple[tuple[float, float], tuple[float, float]]] = (
        (40.0, 110.0),
        (30.0, 100.0),
    )

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        repetitions: int,
        speed_range_rad_s: tuple[float, float] = (1.2, 2.0),
        rest_s: float = 1.0,
    ) -> RandomIntention:
        """A seeded intention of ``repetitions`` movements.

        Args:
            rng: the random stream (seeded by the caller).
            repetitions: number of movements, >= 1.
            speed_range_rad_s: peak joint speed range [rad/s] (sec. 4.3: about 1.2 to 2.0).
            rest_s: pause at rest after each movement [s], >= 0.
        """
        moves, starts, t = [], [], 0.0
        for _ in range(repetitions):
            rep: list[JointMove] = []
            for k, (lo, hi) in enumerate(cls.amplitude_range_deg):
                amplitude = math.radians(rng.uniform(lo, hi))
                speed = rng.uniform(*speed_range_rad_s)
                period = math.pi * amplitude / speed
                delay = 0.0 if k == 0 else rng.uniform(0.0, 0.3) * rep[0].period_s
                rep.append(JointMove(delay, period, amplitude))
            moves.append((rep[0], rep[1]))
            starts.append(t)
            t += max(m.delay_s + m.period_s for m in rep) + rest_s
        return cls(tuple(moves), tuple(starts), rest_s)

    @property
    def duration_s(self) -> float:
        last = self.moves[-1]
        return self.starts_s[-1] + max(m.delay_s + m.period_s for m in last) + self.rest_s

    def repetition_at(self, t_s: float) -> int:
        """0-based repetition under way at ``t_s`` (the last one after the end)."""
        index = 0
        for i, start in enumerate(self.starts_s):
            if t_s >= start:
                index = i
        return index

    def kinematics(
        self, t_s: float
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """(angles [rad], rates [rad/s], accelerations [rad/s^2]) of (shoulder, elbow) at ``t_s``."""
        rep = self.repetition_at(t_s)
        tau0 = t_s - self.starts_s[rep]
        out = ([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
        for k, move in enumerate(self.moves[rep]):
            tau = tau0 - move.delay_s
            if 0.0 < tau < move.period_s:
                w = 2.0 * math.pi / move.period_s
                half = 0.5 * move.amplitude_rad
                out[0][k] = half * (1.0 - math.cos(w * tau))
                out[1][k] = half * w * math.sin(w * tau)
                out[2][k] = half * w * w * math.cos(w * tau)
        return (out[0][0], out[0][1]), (out[1][0], out[1][1]), (out[2][0], out[2][1])


# --- exercise selection ------------------------------------------------------------------------
@dataclass(frozen=True)
class ExercisePlan:
    """A validated exercise selection.

    Attributes:
        sequence: the state-machine exercises in order (None for a random intention: the active
            mode keeps what it had).
        intention: the wearer's own movement (random kind), else None.
        relaxed: the wearer relaxes (no voluntary torque) whatever their capacity.
        description: the selection as the status shows it.
    """

    sequence: tuple[Exercise, ...] | None
    intention: RandomIntention | None
    relaxed: bool
    description: dict[str, Any]


def fsm_duration_s(exercise: Exercise, start: tuple[float, float] = (0.0, 0.0)) -> float:
    """Nominal duration of an exercise [s]: trapezoidal ramps of the slowest joint per state.

    Adds 0.1 s per state for the measured joints to come within the transition tolerance (the
    tracking lag of the PD law at arrival is a few tens of ms).
    """
    v, a = exercise.joint_speed_rad_s, exercise.joint_acceleration_rad_s2
    total, previous = 0.0, start
    for _ in range(exercise.repetitions):
        for state in exercise.states:
            longest = 0.0
            for d in (abs(t - p) for t, p in zip(state.target_rad, previous, strict=True)):
                t = 2.0 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a
                longest = max(longest, t)
            total += longest + state.hold_s + 0.1
            previous = state.target_rad
    return total


def plan_exercise(ex: Mapping[str, Any], library: ExerciseLibrary, reset_seed: int) -> ExercisePlan:
    """The validated plan of an exercise request (the forms in the module docstring).

    Args:
        ex: the request, e.g. ``{"name": "Ex_13"}`` or ``{"kind": "random", "seed": 3}``.
        library: the state-machine exercises a name may refer to.
        reset_seed: the device's seed at its last reset; a random intention without its own
            ``seed`` is drawn from it.

    Raises:
        DeviceError: naming the field that is wrong and what is valid.
    """
    if not isinstance(ex, Mapping):
        raise DeviceError("exercise must be an object")
    kind = ex.get("kind", "Ex")
    if kind not in ("Ex", "random"):
        raise DeviceError(f"exercise.kind must be one of ['Ex', 'random'], got {kind!r}")
    common = {"kind", "repetitions", "relaxed"}
    allowed = (
        common | {"name", "complexity", "speed", "sequence"}
        if kind == "Ex"
        else common | {"speed_min_rad_s", "speed_max_rad_s", "rest_s", "seed"}
    )
    for key in ex:
        if key not in allowed:
            raise DeviceError(
                f"exercise.{key} is not a field of a {kind!r} exercise; valid: {sorted(allowed)}"
            )
    relaxed = ex.get("relaxed", False)
    if not isinstance(relaxed, bool):
        raise DeviceError(f"exercise.relaxed must be true or false, got {relaxed!r}")
    repetitions = ex.get("repetitions")
    if repetitions is not None and (
        isinstance(repetitions, bool)
        or not isinstance(repetitions, int)
        or not 1 <= repetitions <= 100
    ):
        raise DeviceError(
            f"exercise.repetitions must be an integer within 1..100, got {repetitions!r}"
        )
    if kind == "random":
        return random_plan(ex, repetitions or 6, relaxed, reset_seed)
    sequence = exercise_sequence(ex, repetitions, library)
    names = [e.name for e in sequence]
    description: dict[str, Any] = {"kind": "Ex"}
    if len(sequence) == 1:
        description.update(
            name=names[0], complexity=sequence[0].complexity, speed=sequence[0].speed_level
        )
    else:
        description["sequence"] = names
    description["repetitions"] = sequence[0].repetitions
    if relaxed:
        description["relaxed"] = True
    return ExercisePlan(sequence, None, relaxed, description)


def exercise_sequence(
    ex: Mapping[str, Any], repetitions: int | None, library: ExerciseLibrary
) -> tuple[Exercise, ...]:
    """The state-machine exercises an ``"Ex"`` request names, in order.

    Args:
        ex: the request: exactly one of ``name``, ``complexity`` with ``speed``, or
            ``sequence`` (``name`` with the matching ``complexity`` and ``speed`` counts as one,
            the form the status shows).
        repetitions: replaces each exercise's own repetitions (None: the library's).
        library: the exercises the names refer to.

    Raises:
        DeviceError: naming the field that is wrong and what is valid.
    """
    forms = [k for k in ("name", "sequence") if k in ex]
    if "complexity" in ex or "speed" in ex:
        forms.append("complexity/speed")
    if forms == ["name", "complexity/speed"] and ex["name"] == (
        f"Ex_{ex.get('complexity')}{ex.get('speed')}"
    ):
        forms = ["name"]  # the status form names it both ways
    if len(forms) != 1:
        raise DeviceError(
            "exercise needs exactly one of exercise.name (e.g. 'Ex_13'), "
            "exercise.complexity with exercise.speed, or exercise.sequence; "
            f"got {forms or 'none'}"
        )
    if "sequence" in ex:
        names = ex["sequence"]
        if not isinstance(names, list) or not names or len(names) > 50:
            raise DeviceError("exercise.sequence must be a list of 1..50 exercise names")
        for n in names:
            if not isinstance(n, str) or n not in library.names:
                raise DeviceError(
                    f"exercise.sequence entries must be one of {list(library.names)}, got {n!r}"
                )
    elif "name" in ex:
        name = ex["name"]
        if not isinstance(name, str) or name not in library.names:
            raise DeviceError(f"exercise.name must be one of {list(library.names)}, got {name!r}")
        names = [name]
    else:
        for key, levels in (("complexity", COMPLEXITY_LEVELS), ("speed", SPEED_LEVELS)):
            value = ex.get(key)
            # 2.0 equals the level 2 but names no exercise (Ex_2.02): levels are integers.
            if isinstance(value, bool) or not isinstance(value, int) or value not in levels:
                raise DeviceError(f"exercise.{key} must be one of {list(levels)}, got {value!r}")
        names = [f"Ex_{ex['complexity']}{ex['speed']}"]
    out = []
    for n in names:
        exercise = library[n]
        if repetitions is not None:
            exercise = dataclasses.replace(exercise, repetitions=repetitions)
        out.append(exercise)
    return tuple(out)


def random_plan(
    ex: Mapping[str, Any], repetitions: int, relaxed: bool, reset_seed: int
) -> ExercisePlan:
    """The plan of a ``"random"`` request: the wearer's seeded :class:`RandomIntention`.

    Args:
        ex: the request (optional ``speed_min_rad_s``, ``speed_max_rad_s``, ``rest_s``,
            ``seed``).
        repetitions: number of movements, >= 1.
        relaxed: the wearer relaxes whatever their capacity.
        reset_seed: the device's seed at its last reset, drawn from when ``ex`` has no ``seed``.

    Raises:
        DeviceError: naming the field that is wrong and what is valid.
    """

    def number(key: str, default: float, lo: float, hi: float) -> float:
        value = ex.get(key, default)
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not (lo <= value <= hi)
        ):
            raise DeviceError(f"exercise.{key} must be a number within {lo}..{hi}, got {value!r}")
        return float(value)

    v_lo = number("speed_min_rad_s", 1.2, 0.2, 3.0 * math.pi / 2.0)
    v_hi = number("speed_max_rad_s", 2.0, 0.2, 3.0 * math.pi / 2.0)
    if v_hi < v_lo:
        raise DeviceError(
            f"exercise.speed_max_rad_s must be >= speed_min_rad_s ({v_lo}), got {v_hi}"
        )
    rest = number("rest_s", 1.0, 0.0, 30.0)
    seed = ex.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise DeviceError(f"exercise.seed must be an integer >= 0, got {seed!r}")
    stream = np.random.default_rng(
        np.random.SeedSequence([reset_seed, 7]) if seed is None else seed
    )
    intention = RandomIntention.draw(stream, repetitions, (v_lo, v_hi), rest)
    description: dict[str, Any] = {
        "kind": "random",
        "repetitions": repetitions,
        "speed_min_rad_s": v_lo,
        "speed_max_rad_s": v_hi,
        "rest_s": rest,
    }
    if seed is not None:
        description["seed"] = seed
    if relaxed:
        description["relaxed"] = True
    return ExercisePlan(None, intention, relaxed, description)


__all__ = [
    "ExercisePlan",
    "JointMove",
    "RandomIntention",
    "exercise_sequence",
    "fsm_duration_s",
    "plan_exercise",
    "random_plan",
]
