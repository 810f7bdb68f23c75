"""RAUPEX active-mode exercises Ex_ij and their state machine (Tran & Tran, sec. 3.3, Fig. 6).

An exercise Ex_ij has complexity i (1..5) and speed level j (1..3). Complexity selects a sequence
of states; each state is a limit point (shoulder, elbow target) of the desired trajectory. Speed
selects the joint speed: pi/4, 5pi/8, 3pi/2 rad/s (sec. 4.2: "speed varies from pi/4 to 3pi/2
rad/s ... divided into three speed levels"; the middle value is the one given in the text).

The library is data (assets/raupex/exercises.toml, angles in degrees at that edge); this module
parses and validates it and runs one exercise as a state machine:

* the set point of every joint ramps towards the current state's target at the exercise's joint
  speed (each joint independently, so in a two-joint state the joint with the shorter way
  arrives first). The ramp is acceleration-limited (trapezoidal speed profile, see
  :func:`ramp_step`): a pure velocity ramp steps the reference rate at every state change, and the
  tracking law's D-term turns that step into a torque kick of K_d * speed (about 40 N m at the
  middle speed with the default gains). Default 600 deg/s^2 (in the file): the shoulder's
  inertia with a large wearer's arm, about 1 kg m^2, then needs about 10 N m for acceleration,
  which with up to about 25 N m of gravity load near the horizontal and the arm's own dynamics
  stays inside the 44.8 N m of Table 1 (twice that value saturates the shoulder with a 90 kg
  wearer in simulation and the tracking error passes the 10 deg safety limit); the top speed
  3pi/2 rad/s is reached within 0.45 s;
* the machine leaves a state when the ramped set point has reached the target *and* every measured
  joint is within ``tolerance`` of it (the paper: "transitions are triggered by limit points ...
  the signal collected from the position encoder is to lock transition conditions"), optionally
  after the state's ``hold_s``. Requiring the set point to have arrived keeps a joint that happens
  to start near its target (or a wearer pushing ahead) from cutting a state short;
* after the last state (back at zero) one repetition is complete; the sequence restarts until
  ``repetitions`` are done, then the set point holds the last target.

Default tolerance is 3 deg (in the file): above the 2-5 % overshoot the paper reports for moves of
the order of 60-90 deg (1-4.5 deg) so a state is not missed, and well below the 10 deg tracking
error at which the safety layer interrupts (sec. 3.2), so a stalled joint trips the supervisor
rather than the state machine advancing. A joint that never reaches its target stalls the machine
in that state by design; the safety supervisor owns the reaction. How long the arrived set point
has waited for the measured joints (:attr:`ExerciseStateMachine.waiting_s`) tells a therapist so:
in passive mode, where the patient leads, a patient whose own effort falls short of a limit point
waits there without any trip.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.control.raupex_dynamics import (
    ELBOW_FLEXION_RANGE_DEG,
    SHOULDER_FLEXION_RANGE_DEG,
)
from sim.toml_location import line_of

FloatArray = NDArray[np.float64]

COMPLEXITY_LEVELS: tuple[int, ...] = (1, 2, 3, 4, 5)
SPEED_LEVELS: tuple[int, ...] = (1, 2, 3)
# The safety layer interrupts at 10 deg tracking error (sec. 3.2); a transition tolerance at or
# above it could never be the thing that fires.
MAX_TOLERANCE_DEG = 10.0
# Upper bound on a joint speed accepted from the file: 2 pi rad/s, the widest range the paper's
# conclusion envisages for future hardware.
MAX_JOINT_SPEED_DEG_S = 360.0
MAX_JOINT_ACCELERATION_DEG_S2 = 1.0e5
SCHEMA_VERSION = 1
TARGET_MARGIN_DEG = 5.0
"""How far inside Table 2's stops a limit point must stand [deg], except at elbow extension.

The safety supervisor's soft limits stand 2.5 deg inside the stops (``sim.devices.raupex``),
and sec. 4.2 reports 2-5 % overshoot, up to 2.5 deg on the library's moves of about 50 deg: a
target closer than 5 deg would trip the soft limit by its own overshoot. Elbow extension has no
soft limit (0 deg, the arm hanging, is the elbow's home on its stop)."""


def target_range_deg(
    joint_range_deg: tuple[float, float], home_at_lower: bool
) -> tuple[float, float]:
    """The limit points' range within a joint's Table 2 range [deg] (``TARGET_MARGIN_DEG``)."""
    lo, hi = joint_range_deg
    return (lo if home_at_lower else lo + TARGET_MARGIN_DEG, hi - TARGET_MARGIN_DEG)


class ExerciseError(ValueError):
    """An exercise or exercise-library value is invalid."""


class ExerciseFileError(ExerciseError):
    """The exercise file is malformed; the message names file, line, exercise, field and
    expectation (``FILE:LINE: ...``; no line for an unreadable file or data parsed without its
    text)."""


@dataclass(frozen=True)
class ExerciseState:
    """One state of an exercise: a limit point to move to.

    Attributes:
        name: label shown to the therapist, e.g. "upper_arm_up".
        target_rad: (shoulder, elbow) set point [rad], within Table 2's ranges (a library
            file's limit points also 5 deg clear of the stops, ``TARGET_MARGIN_DEG``).
        hold_s: time the joints must stay at the target before the transition [s], >= 0.
    """

    name: str
    target_rad: tuple[float, float]
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.name:
            raise ExerciseError("state name must be a non-empty string")
        if len(self.target_rad) != 2:
            raise ExerciseError(f"state {self.name!r}: target_rad must have 2 entries")
        for joint, value, (lo, hi) in zip(
            ("shoulder", "elbow"),
            self.target_rad,
            (SHOULDER_FLEXION_RANGE_DEG, ELBOW_FLEXION_RANGE_DEG),
            strict=True,
        ):
            if not (
                math.isfinite(value)
                and math.radians(lo) - 1e-12 <= value <= math.radians(hi) + 1e-12
            ):
                raise ExerciseError(
                    f"state {self.name!r}: {joint} target must be within {lo}..{hi} deg, "
                    f"got {math.degrees(value):.3f} deg"
                )
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ExerciseError(f"state {self.name!r}: hold_s must be >= 0, got {self.hold_s}")

    @property
    def target_deg(self) -> tuple[float, float]:
        """(shoulder, elbow) set point [deg]."""
        return (math.degrees(self.target_rad[0]), math.degrees(self.target_rad[1]))


@dataclass(frozen=True)
class Exercise:
    """Exercise Ex_ij: a state sequence (complexity i) run at a joint speed (speed level j).

    Attributes:
        complexity: i, 1..5.
        speed_level: j, 1..3.
        joint_speed_rad_s: ramp speed of every moving joint's set point [rad/s], > 0.
        states: at least 2; the last one returns to (0, 0) so repetitions chain.
        repetitions: how often the sequence runs, >= 1.
        tolerance_rad: transition tolerance on |measured - target| per joint [rad], > 0.
        description: free text for the therapist.
        joint_acceleration_rad_s2: acceleration limit of the set-point ramp [rad/s^2], > 0.
    """

    complexity: int
    speed_level: int
    joint_speed_rad_s: float
    states: tuple[ExerciseState, ...]
    repetitions: int = 3
    tolerance_rad: float = math.radians(3.0)
    description: str = ""
    joint_acceleration_rad_s2: float = math.radians(600.0)

    def __post_init__(self) -> None:
        if self.complexity not in COMPLEXITY_LEVELS:
            raise ExerciseError(
                f"complexity must be one of {COMPLEXITY_LEVELS}, got {self.complexity}"
            )
        if self.speed_level not in SPEED_LEVELS:
            raise ExerciseError(
                f"speed_level must be one of {SPEED_LEVELS}, got {self.speed_level}"
            )
        if not (math.isfinite(self.joint_speed_rad_s) and self.joint_speed_rad_s > 0.0):
            raise ExerciseError(f"joint_speed_rad_s must be > 0, got {self.joint_speed_rad_s}")
        if not (
            math.isfinite(self.joint_acceleration_rad_s2) and self.joint_acceleration_rad_s2 > 0.0
        ):
            raise ExerciseError(
                f"joint_acceleration_rad_s2 must be > 0, got {self.joint_acceleration_rad_s2}"
            )
        if len(self.states) < 2:
            raise ExerciseError(f"{self.name}: needs at least 2 states, got {len(self.states)}")
        if any(abs(v) > 1e-12 for v in self.states[-1].target_rad):
            raise ExerciseError(f"{self.name}: the last state must return to (0, 0)")
        if (
            isinstance(self.repetitions, bool)
            or not isinstance(self.repetitions, int)
            or self.repetitions < 1
        ):
            raise ExerciseError(f"repetitions must be an integer >= 1, got {self.repetitions!r}")
        tol_max = math.radians(MAX_TOLERANCE_DEG)
        if not (math.isfinite(self.tolerance_rad) and 0.0 < self.tolerance_rad < tol_max):
            raise ExerciseError(
                f"tolerance_rad must be within (0, {tol_max:.4f}) rad, got {self.tolerance_rad}"
            )

    @property
    def name(self) -> str:
        """ "Ex_ij", as on the RAUPEX control panel."""
        return f"Ex_{self.complexity}{self.speed_level}"

    def move_distances_rad(self) -> tuple[float, ...]:
        """Distance [rad] of every joint move of one repetition, in state order (shoulder
        first within a state); a joint that keeps its target in a state makes no move."""
        previous = (0.0, 0.0)
        moves = []
        for state in self.states:
            for joint in (0, 1):
                distance = abs(state.target_rad[joint] - previous[joint])
                if distance > 0.0:
                    moves.append(distance)
            previous = state.target_rad
        return tuple(moves)

    def move_peak_speeds_rad_s(self) -> tuple[float, ...]:
        """Peak set-point speed [rad/s] of every move (:meth:`move_distances_rad`): the level's
        speed where the move is long enough to reach it, else the acceleration-limited peak
        (:func:`peak_ramp_speed_rad_s`)."""
        return tuple(
            peak_ramp_speed_rad_s(d, self.joint_speed_rad_s, self.joint_acceleration_rad_s2)
            for d in self.move_distances_rad()
        )


@dataclass(frozen=True)
class ExerciseLibrary:
    """All exercises of one file, addressable by (complexity, speed level) or by name."""

    exercises: tuple[Exercise, ...]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        names = [e.name for e in self.exercises]
        if len(set(names)) != len(names):
            raise ExerciseError(f"{self.source}: duplicate exercises in {names}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.exercises)

    def get(self, complexity: int, speed_level: int) -> Exercise:
        """Ex_ij; raises :class:`ExerciseError` naming the available exercises."""
        return self[f"Ex_{complexity}{speed_level}"]

    def __getitem__(self, name: str) -> Exercise:
        for e in self.exercises:
            if e.name == name:
                return e
        raise ExerciseError(f"no exercise {name!r} in {self.source}; available: {self.names}")

    def __len__(self) -> int:
        return len(self.exercises)


# ---------------------------------------------------------------------------------------------
# File parsing


@dataclass(frozen=True)
class _Place:
    """A place in the file: its label in messages and its key path for the line finder.

    The label says what a therapist knows the place by ("exercise Ex_2j (complexity 2), state
    3"); the key path (``("complexity", 1, "state", 2)``) is how :func:`line_of` finds it.
    """

    label: str = ""
    keys: tuple[str | int, ...] = ()

    def called(self, label: str) -> _Place:
        """The same place under another label (once its level or name is known)."""
        return _Place(label, self.keys)


_ROOT = _Place()


class _Ctx:
    """Location prefix for error messages: ``FILE:LINE: PLACE: field 'KEY': ...``."""

    def __init__(self, path: str, text: str = "") -> None:
        self.path = path
        self.text = text

    def line(self, keys: tuple[str | int, ...]) -> int | None:
        """The line of ``keys`` in the file (or of the table holding it); None without text."""
        if not self.text:
            return None
        # The finder has no line for a key missing from the root table, which has no header;
        # that table's keys start at the top of the file.
        return line_of(self.text, keys) or 1

    def error(self, place: _Place, keys: tuple[str | int, ...], message: str) -> ExerciseFileError:
        """An error at ``keys`` (its line), labelled with ``place``."""
        line = self.line(keys)
        at = f"{self.path}:{line}" if line else self.path
        prefix = f"{at}: {place.label}: " if place.label else f"{at}: "
        return ExerciseFileError(prefix + message)

    def fail(
        self,
        place: _Place,
        field: str,
        expected: str,
        got: Any,
        at: tuple[str | int, ...] | None = None,
    ) -> ExerciseFileError:
        """``field`` of ``place`` holds ``got`` where ``expected`` was; located at ``at`` (a key
        path) if given, else at the field (at its table when it is missing)."""
        keys = (*place.keys, field) if at is None else at
        return self.error(place, keys, f"field {field!r}: expected {expected}, got {got!r}")


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_keys(
    ctx: _Ctx, place: _Place, table: Mapping[str, Any], allowed: set[str], required: set[str]
) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ctx.error(
                place,
                (*place.keys, key),
                f"field {key!r}: unknown field{hint}; known fields: {sorted(allowed)}",
            )
    for key in sorted(required):
        if key not in table:
            raise ctx.fail(place, key, "a value", "missing")


def _table_list(ctx: _Ctx, data: Mapping[str, Any], key: str, what: str) -> list[Mapping[str, Any]]:
    raw = data.get(key)
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        raise ctx.fail(
            _ROOT, key, f"a non-empty array of tables ([[{key}]]) describing {what}", raw
        )
    return raw


def _level(ctx: _Ctx, place: _Place, table: Mapping[str, Any], allowed: tuple[int, ...]) -> int:
    v = table.get("level")
    if isinstance(v, bool) or not isinstance(v, int) or v not in allowed:
        raise ctx.fail(place, "level", f"an integer in {allowed}", v)
    return v


def _parse_speeds(ctx: _Ctx, data: Mapping[str, Any]) -> dict[int, float]:
    speeds: dict[int, float] = {}
    for n, table in enumerate(_table_list(ctx, data, "speed", "the speed levels"), start=1):
        place = _Place(f"speed entry {n}", ("speed", n - 1))
        _check_keys(
            ctx,
            place,
            table,
            {"level", "joint_speed_deg_s", "description"},
            {"level", "joint_speed_deg_s"},
        )
        level = _level(ctx, place, table, SPEED_LEVELS)
        place = place.called(f"speed level {level}")
        if level in speeds:
            raise ctx.fail(place, "level", "each speed level once", level)
        v = table["joint_speed_deg_s"]
        if not (_is_number(v) and 0.0 < v <= MAX_JOINT_SPEED_DEG_S):
            raise ctx.fail(
                place, "joint_speed_deg_s", f"a number in (0, {MAX_JOINT_SPEED_DEG_S}] deg/s", v
            )
        speeds[level] = math.radians(v)
    missing = [lv for lv in SPEED_LEVELS if lv not in speeds]
    if missing:
        # At the first [[speed]] table: the entries stand together there.
        raise ctx.fail(
            _ROOT, "speed", f"an entry for every speed level {SPEED_LEVELS}", f"missing {missing}"
        )
    return speeds


def _parse_state(ctx: _Ctx, place: _Place, table: Mapping[str, Any]) -> ExerciseState:
    _check_keys(
        ctx,
        place,
        table,
        {"name", "shoulder_deg", "elbow_deg", "hold_s"},
        {"name", "shoulder_deg", "elbow_deg"},
    )
    name = table["name"]
    if not isinstance(name, str) or not name.strip():
        raise ctx.fail(place, "name", "a non-empty string", name)
    named = place.called(f"{place.label} ({name!r})")
    target: list[float] = []
    for field, (lo, hi) in (
        ("shoulder_deg", target_range_deg(SHOULDER_FLEXION_RANGE_DEG, home_at_lower=False)),
        ("elbow_deg", target_range_deg(ELBOW_FLEXION_RANGE_DEG, home_at_lower=True)),
    ):
        v = table[field]
        if not (_is_number(v) and lo <= v <= hi):
            raise ctx.fail(
                named,
                field,
                f"a number within {lo:g}..{hi:g} deg (Table 2's range, {TARGET_MARGIN_DEG:g} deg "
                "clear of the stops: the soft limits and overshoot lie between)",
                v,
            )
        target.append(math.radians(v))
    hold = table.get("hold_s", 0.0)
    if not (_is_number(hold) and hold >= 0.0):
        raise ctx.fail(named, "hold_s", "a number >= 0 s", hold)
    return ExerciseState(name=name, target_rad=(target[0], target[1]), hold_s=float(hold))


def _parse_complexity(
    ctx: _Ctx, n: int, table: Mapping[str, Any]
) -> tuple[int, str, tuple[ExerciseState, ...]]:
    place = _Place(f"complexity entry {n}", ("complexity", n - 1))
    _check_keys(ctx, place, table, {"level", "description", "state"}, {"level", "state"})
    level = _level(ctx, place, table, COMPLEXITY_LEVELS)
    place = place.called(f"exercise Ex_{level}j (complexity {level})")
    desc = table.get("description", "")
    if not isinstance(desc, str):
        raise ctx.fail(place, "description", "a string", desc)
    raw_states = table["state"]
    if (
        not isinstance(raw_states, list)
        or len(raw_states) < 2
        or not all(isinstance(s, dict) for s in raw_states)
    ):
        raise ctx.fail(
            place, "state", "an array of at least 2 tables ([[complexity.state]])", raw_states
        )
    states: list[ExerciseState] = []
    previous = (0.0, 0.0)
    for k, raw in enumerate(raw_states, start=1):
        s_place = _Place(f"{place.label}, state {k}", (*place.keys, "state", k - 1))
        state = _parse_state(ctx, s_place, raw)
        if any(s.name == state.name for s in states):
            raise ctx.fail(s_place, "name", "a name unique within the exercise", state.name)
        if all(abs(a - b) < 1e-12 for a, b in zip(state.target_rad, previous, strict=True)):
            # Two fields at fault: the state's table holds both.
            raise ctx.fail(
                s_place.called(f"{s_place.label} ({state.name!r})"),
                "shoulder_deg/elbow_deg",
                "a target that differs from the previous state's (at least one joint must move)",
                state.target_deg,
                at=s_place.keys,
            )
        states.append(state)
        previous = state.target_rad
    if any(abs(v) > 1e-12 for v in states[-1].target_rad):
        last = (*place.keys, "state", len(states) - 1)
        raise ctx.fail(
            place.called(f"{place.label}, state {len(states)} ({states[-1].name!r})"),
            "shoulder_deg/elbow_deg",
            "(0, 0): the last state returns to RAUPEX's zero position so repetitions chain",
            states[-1].target_deg,
            at=last,
        )
    return level, desc, tuple(states)


def parse_exercises(
    data: Mapping[str, Any], source: str = "<memory>", text: str = ""
) -> ExerciseLibrary:
    """Build the library from already-decoded TOML data; ``source`` names it in errors.

    ``text`` is the file's text the data was decoded from: with it, every error names the line
    of its field (``source:LINE: ...``), without it none.
    """
    ctx = _Ctx(source, text)
    _check_keys(
        ctx,
        _ROOT,
        data,
        {
            "schema_version",
            "repetitions",
            "tolerance_deg",
            "acceleration_deg_s2",
            "speed",
            "complexity",
        },
        {
            "schema_version",
            "repetitions",
            "tolerance_deg",
            "acceleration_deg_s2",
            "speed",
            "complexity",
        },
    )
    if data["schema_version"] != SCHEMA_VERSION or isinstance(data["schema_version"], bool):
        raise ctx.fail(_ROOT, "schema_version", f"{SCHEMA_VERSION}", data["schema_version"])
    reps = data["repetitions"]
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ctx.fail(_ROOT, "repetitions", "an integer >= 1", reps)
    tol = data["tolerance_deg"]
    if not (_is_number(tol) and 0.0 < tol < MAX_TOLERANCE_DEG):
        raise ctx.fail(
            _ROOT,
            "tolerance_deg",
            f"a number in (0, {MAX_TOLERANCE_DEG:g}) deg (below the safety interrupt)",
            tol,
        )
    acc = data["acceleration_deg_s2"]
    if not (_is_number(acc) and 0.0 < acc <= MAX_JOINT_ACCELERATION_DEG_S2):
        raise ctx.fail(
            _ROOT,
            "acceleration_deg_s2",
            f"a number in (0, {MAX_JOINT_ACCELERATION_DEG_S2:g}] deg/s^2",
            acc,
        )
    speeds = _parse_speeds(ctx, data)
    sequences: dict[int, tuple[str, tuple[ExerciseState, ...]]] = {}
    for n, table in enumerate(_table_list(ctx, data, "complexity", "the state sequences"), start=1):
        level, desc, states = _parse_complexity(ctx, n, table)
        if level in sequences:
            raise ctx.fail(
                _Place(f"complexity entry {n}", ("complexity", n - 1)),
                "level",
                "each complexity level once",
                level,
            )
        sequences[level] = (desc, states)
    missing = [lv for lv in COMPLEXITY_LEVELS if lv not in sequences]
    if missing:
        raise ctx.fail(
            _ROOT,
            "complexity",
            f"an entry for every complexity level {COMPLEXITY_LEVELS}",
            f"missing {missing}",
        )
    exercises = tuple(
        Exercise(
            complexity=i,
            speed_level=j,
            joint_speed_rad_s=speeds[j],
            states=sequences[i][1],
            repetitions=reps,
            tolerance_rad=math.radians(tol),
            description=sequences[i][0],
            joint_acceleration_rad_s2=math.radians(acc),
        )
        for i in COMPLEXITY_LEVELS
        for j in SPEED_LEVELS
    )
    return ExerciseLibrary(exercises=exercises, source=source)


_TOML_POSITION = re.compile(r"\(at line (\d+), column \d+\)$")
"""Where tomllib (Python 3.11) puts a syntax error's position: at the end of its message only."""


def _syntax_error_line(err: tomllib.TOMLDecodeError, text: str) -> int | None:
    """The line of a TOML syntax error (1-based); "at end of document" is the last line."""
    match = _TOML_POSITION.search(str(err))
    if match:
        return int(match.group(1))
    if str(err).endswith("(at end of document)"):
        return max(1, len(text.splitlines()))
    return None


def load_exercises(path: str | Path) -> ExerciseLibrary:
    """Read and validate an exercise file (see assets/raupex/exercises.toml).

    Raises:
        ExerciseFileError: unreadable file, TOML syntax error (message carries tomllib's line and
            column), or a value that does not fit; the message names the file, the line (that of
            the field, or for a missing key that of the table lacking it), the exercise, the
            field and what was expected, e.g. ``ours.toml:94: exercise Ex_2j (complexity 2),
            state 3 ('forearm_up'): field 'hold_s': expected a number >= 0 s, got -1.0``.
    """
    p = Path(path)
    try:
        # utf-8-sig: a byte-order mark some editors write is no TOML error on line 1.
        text = p.read_text(encoding="utf-8-sig")
    except OSError as err:
        raise ExerciseFileError(f"{p}: cannot read exercise file: {err}") from err
    except UnicodeDecodeError as err:  # a ValueError, not an OSError
        raise ExerciseFileError(f"{p}: cannot read exercise file as UTF-8 text: {err}") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        line = _syntax_error_line(err, text)
        at = f"{p}:{line}" if line else str(p)
        raise ExerciseFileError(f"{at}: TOML syntax error: {err}") from err
    return parse_exercises(data, source=str(p), text=text)


DEFAULT_EXERCISE_FILE = Path(__file__).resolve().parents[2] / "assets" / "raupex" / "exercises.toml"


# ---------------------------------------------------------------------------------------------
# State machine


def ramp_step(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    max_speed: float,
    max_acceleration: float,
    dt_s: float,
) -> tuple[FloatArray, FloatArray]:
    """One tick of an acceleration- and speed-limited ramp, per joint [rad], [rad/s].

    The rate moves by at most ``max_acceleration * dt`` towards the fastest rate that can still
    stop at the target with that deceleration, capped at ``max_speed``. The stopping rate is the
    discrete-time one, a dt (sqrt(1/4 + 2|e| / (a dt^2)) - 1/2): with the position advanced by the
    new rate each tick, the continuous curve sqrt(2 a |e|) brakes too late and the last tick
    would drop several a dt at once. A step that would reach or cross the target lands on it with
    zero rate, so arrival is exact.
    """
    err = target - position
    dv = max_acceleration * dt_s
    v_stop = dv * (np.sqrt(0.25 + 2.0 * np.abs(err) / (dv * dt_s)) - 0.5)
    v_wanted = np.sign(err) * np.minimum(max_speed, v_stop)
    v = np.clip(v_wanted, velocity - dv, velocity + dv)
    p = position + v * dt_s
    done = (target - p) * err <= 0.0
    return np.where(done, target, p), np.where(done, 0.0, v)


def peak_ramp_speed_rad_s(
    distance_rad: float, speed_rad_s: float, acceleration_rad_s2: float
) -> float:
    """Peak speed [rad/s] of a rest-to-rest ramp over ``distance_rad`` [rad] with speed limit
    ``speed_rad_s`` and acceleration limit ``acceleration_rad_s2`` [rad/s^2]: the speed limit
    when the move is at least speed^2 / acceleration long (trapezoid), else sqrt(a d) (triangle).
    """
    if distance_rad < 0.0 or speed_rad_s <= 0.0 or acceleration_rad_s2 <= 0.0:
        raise ExerciseError(
            "distance must be >= 0 and speed and acceleration > 0, got "
            f"{distance_rad}, {speed_rad_s}, {acceleration_rad_s2}"
        )
    return min(speed_rad_s, math.sqrt(acceleration_rad_s2 * distance_rad))


def _ramp_step_joint(
    position: float, velocity: float, target: float, max_speed: float, dv: float, dt_s: float
) -> tuple[float, float]:
    """:func:`ramp_step` for one joint in scalars (``dv`` = acceleration limit times dt)."""
    err = target - position
    v_stop = dv * (math.sqrt(0.25 + 2.0 * abs(err) / (dv * dt_s)) - 0.5)
    wanted = math.copysign(min(max_speed, v_stop), err) if err != 0.0 else 0.0
    v = min(max(wanted, velocity - dv), velocity + dv)
    p = position + v * dt_s
    if (target - p) * err <= 0.0:
        return target, 0.0
    return p, v


@dataclass(frozen=True)
class ExerciseSetpoint:
    """Output of one :meth:`ExerciseStateMachine.step`.

    Attributes:
        theta_rad: ramped set point (shoulder, elbow) [rad], shape (2,).
        dtheta_rad_s: its rate [rad/s], shape (2,) (continuous: the ramp limits acceleration).
        state_index: 0-based index of the state being pursued after this tick's transition check.
        state_name: that state's name.
        repetition: repetitions completed so far.
        finished: all repetitions done; the set point holds the last target.
    """

    theta_rad: FloatArray
    dtheta_rad_s: FloatArray
    state_index: int
    state_name: str
    repetition: int
    finished: bool


class ExerciseStateMachine:
    """Runs one :class:`Exercise` as the finite-state machine of sec. 3.3 (see module docstring)."""

    def __init__(self, exercise: Exercise, start_rad: ArrayLike = (0.0, 0.0)) -> None:
        self._exercise = exercise
        self._sp = np.zeros(2)
        self._dsp = np.zeros(2)
        self._index = 0
        self._repetition = 0
        self._finished = False
        self._held_s = 0.0
        self._waiting_s = 0.0
        self.reset(start_rad)

    @property
    def exercise(self) -> Exercise:
        return self._exercise

    @property
    def state_index(self) -> int:
        return self._index

    @property
    def state_name(self) -> str:
        return self._exercise.states[self._index].name

    @property
    def repetition(self) -> int:
        return self._repetition

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def waiting_s(self) -> float:
        """How long the set point has stood at the state's target with a measured joint still
        outside the tolerance [s]; 0 while it ramps, once the joints are in, and when finished."""
        return self._waiting_s

    @property
    def setpoint_rad(self) -> FloatArray:
        """Current ramped set point [rad], shape (2,) (a copy)."""
        return self._sp.copy()

    def reset(self, start_rad: ArrayLike = (0.0, 0.0)) -> None:
        """Back to state 0, repetition 0; the set point ramps from ``start_rad`` [rad], (2,)."""
        self._index = 0
        self._repetition = 0
        self._finished = False
        self.resync(start_rad)

    def resync(self, theta_rad: ArrayLike, dtheta_rad_s: ArrayLike = (0.0, 0.0)) -> None:
        """Keep the progress but restart the ramp from the measured state.

        Used when active mode takes over: the set point starts where the arm is and as fast as
        it moves, so the tracking error and its rate (and the PD torque) start at zero; the
        acceleration-limited ramp then brings the rate to the state's speed.

        Args:
            theta_rad: [rad], shape (2,). dtheta_rad_s: [rad/s], shape (2,).
        """
        th = np.asarray(theta_rad, dtype=np.float64)
        dth = np.asarray(dtheta_rad_s, dtype=np.float64)
        for name, arr in (("theta_rad", th), ("dtheta_rad_s", dth)):
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ExerciseError(f"{name} must be finite with shape (2,), got {arr!r}")
        self._sp = th.copy()
        self._dsp = dth.copy()
        self._held_s = 0.0
        self._waiting_s = 0.0

    def _output(self) -> ExerciseSetpoint:
        return ExerciseSetpoint(
            theta_rad=self._sp.copy(),
            dtheta_rad_s=self._dsp.copy(),
            state_index=self._index,
            state_name=self.state_name,
            repetition=self._repetition,
            finished=self._finished,
        )

    def step(self, theta_measured_rad: ArrayLike, dt_s: float) -> ExerciseSetpoint:
        """Advance the ramp by ``dt_s`` [s] and check the transition on the measured angles.

        Args:
            theta_measured_rad: robot joint angles from the encoders [rad], shape (2,).
            dt_s: tick length [s], > 0.
        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ExerciseError(f"dt_s must be finite and > 0, got {dt_s}")
        meas = np.asarray(theta_measured_rad, dtype=np.float64)
        if meas.shape != (2,):
            raise ExerciseError(f"theta_measured_rad must be finite with shape (2,), got {meas!r}")
        m0, m1 = float(meas[0]), float(meas[1])
        if not (math.isfinite(m0) and math.isfinite(m1)):
            raise ExerciseError(f"theta_measured_rad must be finite with shape (2,), got {meas!r}")
        if self._finished:
            self._dsp = np.zeros(2)
            return self._output()
        ex = self._exercise
        state = ex.states[self._index]
        t0, t1 = state.target_rad
        # Per joint in scalars (ramp_step on 2-vectors costs more in numpy overhead than maths).
        speed, dv = ex.joint_speed_rad_s, ex.joint_acceleration_rad_s2 * dt_s
        p0, v0 = _ramp_step_joint(float(self._sp[0]), float(self._dsp[0]), t0, speed, dv, dt_s)
        p1, v1 = _ramp_step_joint(float(self._sp[1]), float(self._dsp[1]), t1, speed, dv, dt_s)
        self._sp = np.array([p0, p1])
        self._dsp = np.array([v0, v1])
        # The ramp lands exactly on the target, so equality is the arrival test.
        arrived = p0 == t0 and p1 == t1
        tol = ex.tolerance_rad
        if arrived and abs(m0 - t0) <= tol and abs(m1 - t1) <= tol:
            self._waiting_s = 0.0
            self._held_s += dt_s
            if self._held_s >= state.hold_s:
                self._advance()
        else:
            self._held_s = 0.0
            self._waiting_s = self._waiting_s + dt_s if arrived else 0.0
        return self._output()

    def _advance(self) -> None:
        self._held_s = 0.0
        self._waiting_s = 0.0
        self._index += 1
        if self._index < len(self._exercise.states):
            return
        self._repetition += 1
        if self._repetition >= self._exercise.repetitions:
            self._finished = True
            self._index = len(self._exercise.states) - 1
        else:
            self._index = 0
