"""The RAUPEX exoskeleton device: plant, sensors, wearer, patient-oriented control, safety readings.

RAUPEX (Tran & Tran, paper 001) actuates shoulder and elbow flexion/extension of a wearer
attached by two compliant cuffs (model: :mod:`sim.devices.raupex_model`, numbers and sources:
assets/raupex/README.md). The controllers (:class:`~sim.control.raupex_mode.
PatientOrientedController`: the finite-state machine of the active mode, the variable impedance
of eq. 6 in the passive mode, the force-threshold selection between them, sec. 3.3) see only the
measurements of sec. 3.1:

* motor encoders, 1000 pulses per revolution on the motor shaft, quadrature-decoded (x4, the
  assumption of the README) behind the 70:1 / 50.8:1 drive train, every 1 kHz tick, quantised to
  whole counts; the joint rate is their difference quotient through a 50 Hz first-order
  low-pass (``ENCODER_RATE_FILTER_HZ``);
* two inclinometers on the wearer's upper arm and forearm (segment inclination from the
  vertical plus the gyroscope rate, each with white noise), Kalman-filtered on the sensor's own
  micro-controller (:mod:`sim.control.kalman`) and delivered at ``INCLINOMETER_RATE_HZ``; the
  operator's joint angles theta_O follow from the two inclinations (eq. 2-4 convention);
* the two TIFS cuff force sensors (elastic cuff deformation times its calibrated stiffness, normal
  and axial) with white noise every tick; the controllers get the quasi-interaction forces (the
  modelled load of the relaxed arm removed, :func:`~sim.control.raupex_dynamics.
  quasi_interaction_force`), the safety layer the raw reading (what the skin bears);
* four magnetic limit switches (sec. 3.1, Fig. 4c) a degree inside the mechanical stops at
  shoulder extension and flexion and elbow flexion (safety trips) and at elbow extension, which
  is the zero position the switch homes (not a trip: the arm hangs there at rest).

The wearer is :class:`sim.patient.VolitionalTorque` on the wearer's shoulder and elbow hinges.
Impairment 1 (complete motor injury) gives no voluntary torque: the arm hangs in the cuffs and
the active mode carries it. With some voluntary torque the person follows a plan: the random
sinusoid-like intention of the passive test (the robot follows them), or the set point the state
machine shows (as a participant follows a display). A ``relaxed`` exercise makes the wearer
relax whatever their capacity (healthy operators playing a complete-injury patient, sec. 4.1).
The law runs in the arm's acceleration coordinates and is mapped through its inertia matrix, and
the wearer is familiarised with the device (no weight torque, feed-forward with the inertia they
feel through the impedance law): :meth:`Raupex._make_wearer`, :meth:`Raupex._volitional_torque`.

Exercises (``select_exercise``; the engine validates first, :meth:`Raupex.validate_exercise`
raises :class:`~sim.devices.base.DeviceError` naming the field):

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

Modes: "automatic" (selection by the windowed mean cuff force, Fig. 5), "active" (fixed FSM) and
"passive" (fixed impedance); ``controller_name`` is the law selected: "fsm" or "impedance". A mode
change while running is blended (bumpless, 0.5 s); the engine's deactivate-set_mode-activate
within one tick is recognised as such and does not restart the controller.

Parameters (:class:`sim.params.ParamTable`, the console shows them): the impedance J, D, K per
joint and the inner force-loop gains (eq. 6, ranges from
:data:`~sim.control.raupex_impedance.IMPEDANCE_PARAM_SPECS`), the mode threshold, the
tracking-error limit and the interaction-force limit. The ParamTable ramps live changes (J, D, K over 2 s for a full-range
change); the impedance controller's own ramp is switched off, so values are ramped once and the
value in force the snapshot shows is the one the controller uses.

Safety readings (docs/safety.md): limit switches and cuff force (torque off), soft joint limits
2.5 deg before the stops, robot-wearer error and set-point error above 10 deg (hold: a PD on the
encoders at the posture when tripped, with gravity compensation, :meth:`Raupex.hold_command`);
drive limits 44.8 / 32.5 N m are clamped and reported by the supervisor; deadline 5 ms (hold).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import mujoco
import numpy as np

from sim.anthropometry import Arm, Segment, arm_of, scaled_arm
from sim.control.filters import LowPass
from sim.control.kalman import ConstantVelocityKalman, KalmanConfig
from sim.control.raupex_dynamics import (
    ACTUATED_RANGE_DEG,
    GRAVITY_M_S2,
    JOINT_GEAR_RATIO,
    JOINT_TORQUE_LIMIT_NM,
    ChainParams,
    FrictionParams,
    gravity_torque_pair,
    quasi_interaction_force,
)
from sim.control.raupex_exercises import (
    COMPLEXITY_LEVELS,
    DEFAULT_EXERCISE_FILE,
    SPEED_LEVELS,
    Exercise,
    ExerciseError,
    ExerciseLibrary,
    load_exercises,
)
from sim.control.raupex_impedance import (
    IMPEDANCE_PARAM_SPECS,
    FilteredDerivative,
    ImpedanceParams,
    RaupexMeasurement,
)
from sim.control.raupex_mode import (
    ModeSelectorParams,
    PatientOrientedController,
    RaupexCommand,
    TrackingGains,
)
from sim.devices import raupex_model as rm
from sim.devices.base import Device, DeviceError
from sim.params import ParamSpec, ParamTable
from sim.patient import MotorControl, PatientError, PatientProfile, VolitionalTorque
from sim.safety import ActuatorCommand, SafetyLimits, SafetyReading

# --- sensors (sec. 3.1) ------------------------------------------------------------------------
ENCODER_PULSES_PER_REV = 1000
"""Sec. 2.1 / 3.1: "integrated optical incremental encoders with a resolution of 1000 pulses"."""
ENCODER_QUADRATURE = 4
"""Counts per pulse with quadrature decoding (an assumption, assets/raupex/README.md)."""
ENCODER_RATE_FILTER_HZ = 50.0
"""Low-pass on the 1 kHz count difference: the 2.2e-5 rad count steps give 0.022 rad/s rate
steps per tick; 50 Hz leaves about 0.01 rad/s (0.2 N m through the shoulder D gain) at 3 ms lag,
far inside the 3-4.5 Hz tracking bandwidth."""
INCLINOMETER_RATE_HZ = 200.0
"""Output rate of the MPU-6500 + STM32F405 inclinometers (stated estimate: the paper gives none;
a typical serial stream of a micro-controller filter). The Kalman filter runs at this rate."""
INCLINOMETER_CONFIG = KalmanConfig()
"""Noise of the simulated inclinometers and the filter's model of it are the same (the filter is
tuned to its sensor): 0.5 deg angle, 0.5 deg/s gyroscope rate (reasoning in kalman.py)."""
TIFS_NOISE_N = 0.1
"""TIFS force noise per component [N] (stated estimate: a strain-gauge bridge with amplifier,
about 1 % of the +-10 N range the paper's cuff forces span)."""
LIMIT_SWITCH_MARGIN_DEG = 1.0
"""Magnetic switches close within 1 deg of a mechanical stop (stated estimate, Fig. 4c)."""
SOFT_LIMIT_MARGIN_DEG = 2.5
"""Soft joint limits of the supervisor: 2.5 deg inside the stops, outside every exercise target
(>= 5 deg inside, exercises.toml) plus the 2-5 % overshoot of sec. 4.2 on moves up to 50 deg."""
TRACKING_ERROR_LIMIT_DEG = 10.0
"""Sec. 3.2: the control loop is interrupted "whenever the tracking angle error is over 10 degrees"."""
INTERACTION_FORCE_LIMIT_N = 80.0
"""Default trip level of the raw cuff force [N] (stated estimate): about three times the static
load of a large adult's arm held horizontally on the forearm cuff (25-30 N), well below cuff
forces reported as painful (> 100 N) in exoskeleton interface studies."""
JOINT_SPEED_LIMIT_DEG_S = 360.0
"""Default trip level of either joint's encoder speed [deg/s] (stated estimate): a third above
the fastest exercise speed (3 pi / 2 rad/s = 270 deg/s, sec. 3.3) and three times the
passive-mode movements of sec. 4.3 (1.2-2 rad/s). Beyond it the robot is running away (a
controller fault, or robot and arm coasting together in passive mode, where eq. 6 leaves no
damping to ground) faster than anything the exercises ask for."""
DEADLINE_S = 0.005
"""Response timeout (sec. 3.2): five missed 1 kHz periods (stated estimate)."""
BLEND_TIME_S = 0.5
"""Duration of a bumpless mode blend (the controller default, raupex_mode.py)."""
DEFAULT_EXERCISE = "Ex_11"
_TWO_PI = 2.0 * math.pi
_ACCEL_CEILING = 500.0
_EFFORT: tuple[Literal["effort"], Literal["effort"]] = ("effort", "effort")
_DISABLED = ActuatorCommand((0.0, 0.0), _EFFORT, enabled=False)
_SWITCH_OPEN = SafetyReading("limit switch", 0.0, 0.5, "", "torque_off")
_SWITCH_CLOSED = tuple(
    SafetyReading(f"{where} limit switch", 1.0, 0.5, "", "torque_off")
    for where in ("shoulder extension", "shoulder flexion", "elbow flexion")
)
_MAX_FELT_INERTIA_FACTOR = 10.0
"""Cap of 1 / (1 - k_p) in the wearer's learned inertia (k_p -> 1 leaves only the virtual
coupling, which no inertia model describes)."""
"""Ceiling of the volitional law in acceleration units [rad/s^2] (its largest accepted
strength): never reached; strength is clipped in torque after the inertia map."""

_ACTIVE_MODE = {"automatic": "automatic", "active": "active", "passive": "passive"}
_CONTROLLER_OF = {"active": "fsm", "passive": "impedance"}
# Degrees at the edge: soft limits and switches of each joint end (lower, upper).
_SHOULDER_RANGE_DEG, _ELBOW_RANGE_DEG = ACTUATED_RANGE_DEG

# The impedance parameters as declared by the controller, renamed with their units and ramped by
# the ParamTable (2 s for a full-range change keeps the per-tick torque change tiny, see tests).
_IMPEDANCE_PARAM_NAMES: dict[str, str] = {
    "inertia_shoulder_kgm2": "j_shoulder_kgm2",
    "inertia_elbow_kgm2": "j_elbow_kgm2",
    "damping_shoulder_nms": "d_shoulder_nm_s_rad",
    "damping_elbow_nms": "d_elbow_nm_s_rad",
    "stiffness_shoulder_nm": "k_shoulder_nm_rad",
    "stiffness_elbow_nm": "k_elbow_nm_rad",
    "force_kp": "force_kp",
    "force_kd_s": "force_kd_s",
}
IMPEDANCE_RAMP_TIME_S = 2.0


def _param_specs() -> list[ParamSpec]:
    specs = [
        ParamSpec(
            _IMPEDANCE_PARAM_NAMES[s.name],
            s.default,
            s.min,
            s.max,
            s.unit,
            s.description,
            IMPEDANCE_RAMP_TIME_S,
        )
        for s in IMPEDANCE_PARAM_SPECS
    ]
    selector = ModeSelectorParams()
    specs += [
        ParamSpec(
            "mode_threshold_n",
            selector.enter_passive_force_n,
            0.1,
            50.0,
            "N",
            "automatic mode: windowed mean cuff force above which passive mode is entered; "
            "it is left below a third of it (the selector's 3:1 hysteresis)",
            0.0,
        ),
        ParamSpec(
            "tracking_error_limit_deg",
            TRACKING_ERROR_LIMIT_DEG,
            2.0,
            20.0,
            "deg",
            "trip level of the robot-wearer and set-point errors (hold); the paper's 10 deg",
            0.0,
        ),
        ParamSpec(
            "interaction_force_limit_n",
            INTERACTION_FORCE_LIMIT_N,
            10.0,
            200.0,
            "N",
            "trip level of the measured force at either cuff (torque off)",
            0.0,
        ),
        ParamSpec(
            "joint_speed_limit_deg_s",
            JOINT_SPEED_LIMIT_DEG_S,
            30.0,
            720.0,
            "deg/s",
            "trip level of either joint's encoder speed (hold)",
            0.0,
        ),
    ]
    return specs


_OPTIONS: dict[str, type | tuple[type, ...]] = {
    "exercise_file": (str, Path),
    "cuff_stiffness_n_m": (int, float),
    "passive_joints": bool,
    "fit_links": bool,
    "sensor_noise": bool,
}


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
            rep = []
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


def _fsm_duration_s(exercise: Exercise, start: tuple[float, float] = (0.0, 0.0)) -> float:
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


def _measured_arm(profile: PatientProfile) -> Arm:
    """De Leva's segments of ``profile``, upper arm and forearm stretched to measured lengths.

    Where a length was measured (RAUPEX operators A-D, Table 4) it replaces the table's; mass
    stays the table's share of body mass, the CoM keeps its fraction of the length, the moments
    of inertia scale with length squared (same radii of gyration in % of length).
    """
    arm = arm_of(profile.person)

    def stretched(seg: Segment, length: float | None) -> Segment:
        if length is None:
            return seg
        f = length / seg.length_m
        return Segment(
            seg.mass_kg,
            length,
            seg.com_m * f,
            tuple(i * f * f for i in seg.inertia_kgm2),  # type: ignore[arg-type]
        )

    return Arm(
        stretched(arm.upper_arm, profile.upper_arm_m),
        stretched(arm.forearm, profile.forearm_m),
        arm.hand,
    )


@dataclass(frozen=True)
class ArmDynamics:
    """A two-link chain's inertia (eq. 2) and an arm's gravity (eq. 4), scalar for per-tick use.

    M(th) = [[alpha + 2 beta cos th2, gamma + beta cos th2], [gamma + beta cos th2, delta]],
    g1 = a1 sin th1 + a2 sin(th1 + th2), g2 = a2 sin(th1 + th2).

    Attributes:
        alpha, beta, gamma, delta: inertia constants [kg m^2] (delta = gamma for a bare arm;
            a reflected rotor inertia adds to alpha and delta only).
        a1, a2: gravity constants [N m].
    """

    alpha: float
    beta: float
    gamma: float
    delta: float
    a1: float
    a2: float

    @classmethod
    def of(cls, arm: Arm) -> ArmDynamics:
        ua, fa, hd = arm.upper_arm, arm.forearm, arm.hand
        m2 = fa.mass_kg + hd.mass_kg
        lc2 = (fa.mass_kg * fa.com_m + hd.mass_kg * (fa.length_m + hd.com_m)) / m2
        i2 = (
            fa.inertia_kgm2[1]
            + fa.mass_kg * (fa.com_m - lc2) ** 2
            + hd.inertia_kgm2[1]
            + hd.mass_kg * (fa.length_m + hd.com_m - lc2) ** 2
        )
        l1 = ua.length_m
        gamma = m2 * lc2**2 + i2
        g = GRAVITY_M_S2
        return cls(
            alpha=ua.inertia_kgm2[1] + ua.mass_kg * ua.com_m**2 + m2 * l1**2 + gamma,
            beta=m2 * l1 * lc2,
            gamma=gamma,
            delta=gamma,
            a1=g * (ua.mass_kg * ua.com_m + m2 * l1),
            a2=g * m2 * lc2,
        )

    def plus_inertia(self, chain: ChainParams) -> ArmDynamics:
        """This gravity with the inertia of ``chain`` (eq. 2, reflected rotor inertia included) added."""
        l1, m2 = chain.l1_m, chain.link2.mass_kg
        lc2 = chain.link2.com_m
        gamma = m2 * lc2**2 + chain.link2.inertia_kgm2
        alpha = chain.link1.mass_kg * chain.link1.com_m**2 + chain.link1.inertia_kgm2
        alpha += m2 * l1**2 + gamma
        r1, r2 = chain.rotor_inertia_kgm2
        return dataclasses.replace(
            self,
            alpha=self.alpha + alpha + r1,
            beta=self.beta + m2 * l1 * lc2,
            gamma=self.gamma + gamma,
            delta=self.delta + gamma + r2,
        )

    def mass_matrix(self, th2: float) -> tuple[float, float, float]:
        """(M11, M12, M22) [kg m^2] at elbow angle ``th2`` [rad]."""
        c = self.beta * math.cos(th2)
        return self.alpha + 2.0 * c, self.gamma + c, self.delta

    def gravity(self, th1: float, th2: float) -> tuple[float, float]:
        """(g1, g2) [N m] of eq. 4 for the arm."""
        s12 = self.a2 * math.sin(th1 + th2)
        return self.a1 * math.sin(th1) + s12, s12

    def gravity_acceleration(self, th1: float, th2: float) -> tuple[float, float]:
        """M^-1 G [rad/s^2]: the joint accelerations the arm's weight alone would cause."""
        m11, m12, m22 = self.mass_matrix(th2)
        g1, g2 = self.gravity(th1, th2)
        det = m11 * m22 - m12 * m12
        return (m22 * g1 - m12 * g2) / det, (m11 * g2 - m12 * g1) / det


class Raupex(Device):
    """RAUPEX worn by a simulated person.

    Args:
        patient: wearer profile (default: :class:`~sim.patient.PatientProfile()`).
        mode: initial mode, one of ``modes``.
        **options: ``exercise_file`` (path of an exercise library, default
            assets/raupex/exercises.toml), ``cuff_stiffness_n_m`` (200..20000, default 2000),
            ``passive_joints`` (bool, default True: passive abduction and wrist hinges),
            ``fit_links`` (bool, default True: the slider links set to the wearer's segment
            lengths, Table 2 range), ``sensor_noise`` (bool, default True).
    """

    name: ClassVar[str] = "raupex"
    modes: ClassVar[tuple[str, ...]] = ("automatic", "active", "passive")

    def __init__(
        self, patient: PatientProfile | None = None, mode: str = "automatic", **options: Any
    ) -> None:
        super().__init__()
        for key, value in options.items():
            kinds = _OPTIONS.get(key)
            if kinds is None:
                raise DeviceError(f"unknown option {key!r}; valid: {sorted(_OPTIONS)}")
            bad_bool = isinstance(value, bool) and kinds is not bool
            if bad_bool or not isinstance(value, kinds):
                raise DeviceError(f"option {key} has the wrong type {type(value).__name__}")
        if patient is not None and not isinstance(patient, PatientProfile):
            raise DeviceError(f"patient must be a PatientProfile, got {type(patient).__name__}")
        self._options = dict(options)
        try:
            self.library: ExerciseLibrary = load_exercises(
                options.get("exercise_file", DEFAULT_EXERCISE_FILE)
            )
        except ExerciseError as exc:
            raise DeviceError(str(exc)) from None
        self._noise = bool(options.get("sensor_noise", True))
        self.actuator_names = ("shoulder_motor", "elbow_motor")
        self.params = ParamTable(_param_specs())
        self.limits = SafetyLimits(
            effort_limits=JOINT_TORQUE_LIMIT_NM,
            velocity_limits=(math.inf, math.inf),
            deadline_s=DEADLINE_S,
            deadline_category="hold",
        )
        self.patient = patient or PatientProfile()
        self._reset_seed = 0
        self._request: dict[str, Any] = {"name": DEFAULT_EXERCISE}
        self._plan = self._plan_of(self._request)
        self._fsm_sequence = self._plan.sequence or ()
        self._build()
        self.set_mode(mode)
        self.reset(0)

    # -- model --------------------------------------------------------------------------------------
    def _build(self) -> None:
        estimate = _measured_arm(self.patient)
        self.estimated_arm = estimate
        self.true_arm = scaled_arm(estimate, 1.0 + self.patient.body_error, 1.0)
        if self._options.get("fit_links", True):
            links = rm.fitted_link_lengths(estimate)
        else:
            links = (rm.RaupexModelSpec.upper_arm_link_m, rm.RaupexModelSpec.forearm_link_m)
        try:
            self.spec = rm.RaupexModelSpec(
                *links,
                cuff_stiffness_n_m=float(self._options.get("cuff_stiffness_n_m", 2000.0)),
                passive_joints=bool(self._options.get("passive_joints", True)),
            )
        except rm.RaupexModelError as exc:
            raise DeviceError(str(exc)) from None
        self._xml = rm.build_mjcf(self.spec, self.true_arm)
        self.model = mujoco.MjModel.from_xml_string(self._xml)
        self.data = mujoco.MjData(self.model)
        m = self.model

        def ident(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise DeviceError(f"model has no {name!r}")
            return i

        joint, act, sensor = (
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_ACTUATOR,
            mujoco.mjtObj.mjOBJ_SENSOR,
        )
        robot = [ident(joint, j) for j in rm.ACTUATED_JOINTS]
        wearer = [ident(joint, j) for j in rm.WEARER_FLEXION_JOINTS]
        self._robot_qpos = tuple(int(m.jnt_qposadr[j]) for j in robot)
        self._robot_dof = tuple(int(m.jnt_dofadr[j]) for j in robot)
        self._wearer_qpos = tuple(int(m.jnt_qposadr[j]) for j in wearer)
        self._wearer_dof = tuple(int(m.jnt_dofadr[j]) for j in wearer)
        self._act = tuple(ident(act, a) for a in rm.ACTUATORS)
        self._act_wearer = (
            ident(act, rm.WEARER_SHOULDER_ACTUATOR),
            ident(act, rm.WEARER_ELBOW_ACTUATOR),
        )
        self._axis_adr = tuple(
            int(m.sensor_adr[ident(sensor, s)]) for s in rm.INCLINOMETER_AXIS_SENSORS
        )
        self._deformation_adr = tuple(
            int(m.sensor_adr[ident(sensor, s)]) for s in rm.CUFF_DEFORMATION_SENSORS
        )
        self._substeps = max(1, round(self.control_dt_s / m.opt.timestep))
        self._counts_per_rad = tuple(
            ENCODER_PULSES_PER_REV * ENCODER_QUADRATURE * n / (2.0 * math.pi)
            for n in JOINT_GEAR_RATIO
        )
        # Controllers' models: the combined chain from the anthropometric estimate (the true
        # arm may differ by body_error); friction identified on the robot alone, so the
        # wearer's own joint damping is not compensated.
        self.chain = rm.combined_chain_params(self.spec, estimate)
        self.robot_chain = rm.robot_chain_params(self.spec)
        robot_friction = rm.robot_friction_params()
        self.friction = FrictionParams(
            robot_friction.viscous_robot_nms,
            robot_friction.coulomb_robot_nm,
            (0.0, 0.0),
            robot_friction.smoothing_velocity_rad_s,
        )
        self.cuff = rm.cuff_geometry(self.spec)
        self._k_cuff = self.spec.cuff_stiffness_n_m
        self._hold_gains = TrackingGains()
        # The wearer's own arm, and arm plus device (for the inertia they feel in passive mode).
        self.wearer_model = ArmDynamics.of(self.true_arm)
        self.worn_model = self.wearer_model.plus_inertia(self.robot_chain)
        lo_s, hi_s = _SHOULDER_RANGE_DEG
        lo_e, hi_e = _ELBOW_RANGE_DEG
        sw = math.radians(LIMIT_SWITCH_MARGIN_DEG)
        # True-angle switch points: (shoulder extension, shoulder flexion, elbow flexion,
        # elbow extension = homing).
        self._switch_rad = (
            math.radians(lo_s) + sw,
            math.radians(hi_s) - sw,
            math.radians(hi_e) - sw,
            math.radians(lo_e) + sw,
        )
        self._soft_deg = (
            lo_s + SOFT_LIMIT_MARGIN_DEG,
            hi_s - SOFT_LIMIT_MARGIN_DEG,
            hi_e - SOFT_LIMIT_MARGIN_DEG,
        )

    @property
    def model_xml(self) -> str:
        return self._xml

    # -- configuration --------------------------------------------------------------------------------
    def validate_patient(self, patient: Mapping[str, Any]) -> None:
        try:
            PatientProfile.from_mapping(patient)
        except PatientError as exc:
            raise DeviceError(str(exc)) from None

    def set_patient(self, patient: Mapping[str, Any]) -> None:
        try:
            self.patient = PatientProfile.from_mapping(patient)
        except PatientError as exc:
            raise DeviceError(str(exc)) from None
        self._build()

    def validate_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._plan_of(exercise)

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._plan = self._plan_of(exercise)
        self._request = dict(exercise)
        if self._plan.sequence is not None:
            self._fsm_sequence = self._plan.sequence
        self._start_exercise()

    def _plan_of(self, ex: Mapping[str, Any]) -> ExercisePlan:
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
            return self._random_plan(ex, repetitions or 6, relaxed)
        sequence = self._sequence_of(ex, repetitions)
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

    def _sequence_of(self, ex: Mapping[str, Any], repetitions: int | None) -> tuple[Exercise, ...]:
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
                if not isinstance(n, str) or n not in self.library.names:
                    raise DeviceError(
                        f"exercise.sequence entries must be one of {list(self.library.names)}, got {n!r}"
                    )
        elif "name" in ex:
            name = ex["name"]
            if not isinstance(name, str) or name not in self.library.names:
                raise DeviceError(
                    f"exercise.name must be one of {list(self.library.names)}, got {name!r}"
                )
            names = [name]
        else:
            for key, levels in (("complexity", COMPLEXITY_LEVELS), ("speed", SPEED_LEVELS)):
                value = ex.get(key)
                if isinstance(value, bool) or value not in levels:
                    raise DeviceError(
                        f"exercise.{key} must be one of {list(levels)}, got {value!r}"
                    )
            names = [f"Ex_{ex['complexity']}{ex['speed']}"]
        out = []
        for n in names:
            exercise = self.library[n]
            if repetitions is not None:
                exercise = dataclasses.replace(exercise, repetitions=repetitions)
            out.append(exercise)
        return tuple(out)

    def _random_plan(self, ex: Mapping[str, Any], repetitions: int, relaxed: bool) -> ExercisePlan:
        def number(key: str, default: float, lo: float, hi: float) -> float:
            value = ex.get(key, default)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (lo <= value <= hi)
            ):
                raise DeviceError(
                    f"exercise.{key} must be a number within {lo}..{hi}, got {value!r}"
                )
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
            np.random.SeedSequence([self._reset_seed, 7]) if seed is None else seed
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

    def planned_duration_s(self) -> float:
        """Nominal duration of the selected exercise [s] (the state machine's from its ramps)."""
        if self._plan.intention is not None:
            return self._plan.intention.duration_s
        return sum(_fsm_duration_s(e) for e in self._fsm_sequence)

    @property
    def exercise_plan(self) -> ExercisePlan:
        return self._plan

    @property
    def controller_name(self) -> str:
        return _CONTROLLER_OF[self._poc.selector.mode]

    @property
    def controller(self) -> PatientOrientedController:
        """The patient-oriented controller (read-only use: inspection and tests)."""
        return self._poc

    def status_extra(self) -> dict[str, Any]:
        fsm = self._poc.state_machine
        return {
            "exercise": dict(self._plan.description),
            "fsm_exercise": fsm.exercise.name,
            "fsm_state": fsm.state_name,
            "selected_mode": self._poc.selector.mode,
            "patient_profile": self.patient.to_dict(),
        }

    def set_mode(self, mode: str) -> None:
        super().set_mode(mode)
        if hasattr(self, "_poc"):
            self._poc.set_mode_setting(_ACTIVE_MODE[mode])  # type: ignore[arg-type]

    # -- lifecycle ------------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        m, d = self.model, self.data
        self._reset_seed = seed
        streams = np.random.SeedSequence(seed).spawn(2)
        self._sensor_rng = np.random.default_rng(streams[0])
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        s = self.params
        self._impedance_values = tuple(s[n] for n in _IMPEDANCE_PARAM_NAMES.values())
        self._threshold_in_use = s["mode_threshold_n"]
        self._params_view: Mapping[str, float] | None = None
        self._poc = PatientOrientedController(
            self.chain,
            self.friction,
            self.cuff,
            self._fsm_sequence[0],
            robot_chain=None,
            impedance_params=self._impedance_params(),
            selector_params=self._selector_params(),
            setting=_ACTIVE_MODE[self.mode],  # type: ignore[arg-type]
            blend_time_s=BLEND_TIME_S,
            impedance_ramp_time_constant_s=0.0,
        )
        self.wearer = self._make_wearer(np.random.default_rng(streams[1]))
        self._kalman = (
            ConstantVelocityKalman(INCLINOMETER_CONFIG),
            ConstantVelocityKalman(INCLINOMETER_CONFIG),
        )
        self._incl_period_s = 1.0 / INCLINOMETER_RATE_HZ
        self._incl_every = max(1, round(self._incl_period_s / self.control_dt_s))
        self._rate_filters = (
            LowPass(ENCODER_RATE_FILTER_HZ, self.control_dt_s),
            LowPass(ENCODER_RATE_FILTER_HZ, self.control_dt_s),
        )
        self._accel = FilteredDerivative(10.0)
        self._ticks = 0
        self._deactivated_tick = -1
        self._running = False
        self._drives_enabled = False
        self._idle_hold: tuple[float, float] | None = None
        self._command: RaupexCommand | None = None
        self._tau_cmd = (0.0, 0.0)
        self._applied = (0.0, 0.0)
        self._tau_wearer = (0.0, 0.0)
        # A random intention without its own seed is redrawn from the new seed.
        self._plan = self._plan_of(self._request)
        if self._plan.sequence is not None:
            self._fsm_sequence = self._plan.sequence
        self._start_exercise()
        self._sense_now(first=True)

    def _make_wearer(self, rng: np.random.Generator) -> VolitionalTorque:
        """The volitional model in the arm's acceleration coordinates (computed-torque form).

        :class:`~sim.patient.VolitionalTorque` is a per-joint law (gains from one inertia per
        joint). On the two-joint arm the inertia matrix is strongly coupled (M12 is about twice
        M22: the elbow is three times more mobile when the shoulder moves too), and per-joint
        gains sized on M11 and M22 with the 40 ms feedback delay make the free arm unstable
        (a simulated arm holding a posture diverges within two seconds). A practised mover's
        internal model is the limb's full dynamics: the law runs with unit inertia per joint,
        its output is a joint acceleration, and the torque is M(theta) times it
        (:meth:`drive_wearer`), so feed-forward, feedback and the gravity model are all
        M-weighted and each joint's loop has the law's 1 Hz design bandwidth. Strength is then
        clipped in torque (50 N m x capacity), motor noise set so the elbow gets the law's
        0.15 N m, and the gravity-adaptation normalisers are the arm's largest gravity torques
        divided by the diagonal inertia with the elbow at 90 deg.
        """
        base = MotorControl()
        dyn = self.wearer_model
        m11, _, m22 = dyn.mass_matrix(math.pi / 2.0)
        params = dataclasses.replace(
            base, strength_nm=_ACCEL_CEILING, noise_nm=base.noise_nm / dyn.delta
        )
        self._strength_nm = base.strength_nm * (1.0 - self.patient.impairment)
        wearer = VolitionalTorque(
            (1.0, 1.0),
            self.patient.impairment,
            self.control_dt_s,
            rng,
            params,
            gravity_scale_nm=((dyn.a1 + dyn.a2) / m11, dyn.a2 / m22),
        )
        wearer.reset((0.0, 0.0), (0.0, 0.0))
        return wearer

    def _start_exercise(self) -> None:
        """Exercise back to its beginning: time zero, first state machine exercise, wearer at rest."""
        self._exercise_time = 0.0
        self._seq_index = 0
        self._finished = False
        self._plan_target = (0.0, 0.0)
        self._plan_rate = (0.0, 0.0)
        self._last_setpoint = (0.0, 0.0)
        self._last_setpoint_rate = (0.0, 0.0)
        if hasattr(self, "_poc"):
            self._poc.set_exercise(self._fsm_sequence[0])
        self._relaxed = self._plan.relaxed

    def _impedance_params(self) -> ImpedanceParams:
        return ImpedanceParams(
            **dict(zip(_IMPEDANCE_PARAM_NAMES, self._impedance_values, strict=True))
        )

    def _selector_params(self) -> ModeSelectorParams:
        enter = self._threshold_in_use
        return dataclasses.replace(
            ModeSelectorParams(), enter_passive_force_n=enter, exit_passive_force_n=enter / 3.0
        )

    def activate(self) -> None:
        self._idle_hold = None
        if self._running is False and self._deactivated_tick == self._ticks:
            # deactivate + activate within one tick: the engine's live mode change, which the
            # controller blends; restarting it would step the torque.
            self._running = True
            return
        self._running = True
        fsm = self._poc.state_machine
        if fsm.finished and self._seq_index == len(self._fsm_sequence) - 1:
            self._start_exercise()
        self._poc.reset()

    def deactivate(self) -> None:
        self._running = False
        self._deactivated_tick = self._ticks
        # Drives that were holding or moving the arm keep holding it where it is; drives that
        # were off (never started, or a torque-off trip) stay off.
        self._idle_hold = self._theta_r if self._drives_enabled else None

    # -- the tick -------------------------------------------------------------------------------------
    def sense(self, t_s: float) -> None:
        self._sense_now()

    def _sense_now(self, first: bool = False) -> None:
        d, rng, noise = self.data, self._sensor_rng, self._noise
        qpos, sd = d.qpos, d.sensordata
        dt = self.control_dt_s
        # Encoders: whole counts of the motor-side encoder, rate from their difference.
        c0, c1 = self._counts_per_rad
        th0, th1 = float(qpos[self._robot_qpos[0]]), float(qpos[self._robot_qpos[1]])
        r0, r1 = math.floor(th0 * c0) / c0, math.floor(th1 * c1) / c1
        f0, f1 = self._rate_filters
        if first:
            f0.reset(0.0)
            f1.reset(0.0)
            self._theta_prev = (r0, r1)
        p0, p1 = self._theta_prev
        rate = (f0.step((r0 - p0) / dt), f1.step((r1 - p1) / dt))
        self._theta_prev = self._theta_r = (r0, r1)
        self._theta_r_true = (th0, th1)
        self._dtheta_r = rate
        # Inclinometers on the device's own clock (ticks since reset): segment inclination from
        # the vertical and the gyroscope, each with noise, Kalman-filtered on the sensor.
        if first or self._ticks % self._incl_every == 0:
            self._sample_inclinometers(first)
        # TIFS: elastic cuff deformation (normal, lateral, axial) times the calibrated stiffness.
        k = self._k_cuff
        u, f = self._deformation_adr
        raw = [k * float(sd[u]), k * float(sd[u + 2]), k * float(sd[f]), k * float(sd[f + 2])]
        if noise:
            n = rng.standard_normal(4).tolist()
            raw = [
                raw[0] + TIFS_NOISE_N * n[0],
                raw[1] + TIFS_NOISE_N * n[1],
                raw[2] + TIFS_NOISE_N * n[2],
                raw[3] + TIFS_NOISE_N * n[3],
            ]
        self._cuff_raw = ((raw[0], raw[1]), (raw[2], raw[3]))
        self._theta_r_arr = np.array(self._theta_r)
        self._dtheta_r_arr = np.array(rate)
        accel = np.array(self._accel.step_pair(rate[0], rate[1], dt))
        self._quasi = quasi_interaction_force(
            np.array(self._cuff_raw),
            self._theta_r_arr,
            self.chain,
            self.robot_chain,
            self.cuff,
            self._dtheta_r_arr,
            accel,
        )
        sw = self._switch_rad
        self._switches = (
            1.0 if th0 <= sw[0] else 0.0,
            1.0 if th0 >= sw[1] else 0.0,
            1.0 if th1 >= sw[2] else 0.0,
            1.0 if th1 <= sw[3] else 0.0,
        )

    def _sample_inclinometers(self, first: bool) -> None:
        d, rng, cfg = self.data, self._sensor_rng, INCLINOMETER_CONFIG
        sd, qvel = d.sensordata, d.qvel
        phi = [rm.inclination_from_axis(sd[a : a + 3]) for a in self._axis_adr]
        w1 = float(qvel[self._wearer_dof[0]])
        gyro = (w1, w1 + float(qvel[self._wearer_dof[1]]))
        if first:
            for kf, p in zip(self._kalman, phi, strict=True):
                kf.reset(p, 0.0)
        for kf, p, w in zip(self._kalman, phi, gyro, strict=True):
            if self._noise:
                p += cfg.angle_noise_std_rad * rng.standard_normal()
                w += cfg.rate_noise_std_rad_s * rng.standard_normal()
            # The forearm's inclination passes 180 deg (shoulder + elbow flexion up to
            # 270 deg) where atan2 wraps: unwrap to the turn nearest the filter's estimate.
            p += _TWO_PI * round((kf.angle_rad - p) / _TWO_PI)
            kf.step(self._incl_period_s, p, w)
        a1, a2 = self._kalman
        self._theta_o = (a1.angle_rad, a2.angle_rad - a1.angle_rad)
        self._dtheta_o = (a1.rate_rad_s, a2.rate_rad_s - a1.rate_rad_s)

    def drive_wearer(self, t_s: float) -> None:
        if self._running:
            self._exercise_time += self.control_dt_s
        d = self.data
        intention = self._plan.intention
        if intention is not None:
            if self._running:
                target, rate, accel = intention.kinematics(self._exercise_time)
            else:
                target, rate, accel = self._plan_target, (0.0, 0.0), (0.0, 0.0)
        else:
            # The set point the state machine shows; its acceleration from the last two ticks,
            # bounded by the ramp's own limit (a resync of the set point or a pause steps the
            # rate, which a person watching the display does not take as an acceleration).
            target = self._last_setpoint
            if self._running:
                rate = self._last_setpoint_rate
                a_max = self._fsm_sequence[self._seq_index].joint_acceleration_rad_s2
                dt = self.control_dt_s
                accel = (
                    max(-a_max, min(a_max, (rate[0] - self._plan_rate[0]) / dt)),
                    max(-a_max, min(a_max, (rate[1] - self._plan_rate[1]) / dt)),
                )
            else:
                rate, accel = (0.0, 0.0), (0.0, 0.0)
        self._plan_target, self._plan_rate = target, rate
        qpos, qvel = d.qpos, d.qvel
        theta = (float(qpos[self._wearer_qpos[0]]), float(qpos[self._wearer_qpos[1]]))
        dtheta = (float(qvel[self._wearer_dof[0]]), float(qvel[self._wearer_dof[1]]))
        tau = (0.0, 0.0)
        if not self._relaxed and self.wearer.capacity > 0.0:
            tau = self._volitional_torque(theta, dtheta, target, rate, accel)
        self._tau_wearer = tau
        d.ctrl[self._act_wearer[0]] = tau[0]
        d.ctrl[self._act_wearer[1]] = tau[1]

    def _volitional_torque(
        self,
        theta: tuple[float, float],
        dtheta: tuple[float, float],
        target: tuple[float, float],
        rate: tuple[float, float],
        accel: tuple[float, float],
    ) -> tuple[float, float]:
        """The familiarised wearer's joint torques [N m] (see :meth:`_make_wearer`).

        The device carries the arm's weight in both modes (eq. 4 on the combined chain), so a
        familiarised wearer issues no weight torque (the law's integral learns what is left).
        What they have learned is the inertia they drive, M_ff: their arm's M_O in active mode
        (the robot moves itself); in passive mode, with the cuffs stiff against the impedance
        law, robot and arm move as (M_O + M_R) ddtheta = (1 - k_p) tau_wearer + k_p tau_I
        (raupex_impedance.py's closed loop with the cuff torque eliminated), so the wearer
        feels (M_O + M_R) / (1 - k_p); M_ff blends the two with the passive weight.

        Torque = M_fb u + (M_ff - M_fb) ddtheta_plan, u the volitional law's acceleration
        command (feed-forward, delayed feedback, integral). The feedback map M_fb is M_ff
        scaled so that its elbow entry is the bare arm's: it has the coupling of the plant the
        wearer drives (so a shoulder correction does not move the elbow), and the loop gain
        the law was designed for at the joint whose arm-in-cuff resonance (several Hz) is
        nearest the 75 ms of feedback delay and activation; scaled to the felt inertia
        instead, the delayed feedback destabilises that resonance when the robot holds still.
        """
        dyn = self.wearer_model
        u = self.wearer.step(theta, dtheta, target, rate, accel, (0.0, 0.0))
        o11, o12, o22 = dyn.mass_matrix(theta[1])
        cmd = self._command
        weight = cmd.passive_weight if (self._running and cmd is not None) else 0.0
        if weight > 0.0:
            felt = 1.0 / max(1.0 - self.params["force_kp"], 1.0 / _MAX_FELT_INERTIA_FACTOR)
            w11, w12, w22 = self.worn_model.mass_matrix(theta[1])
            f11 = o11 + weight * (felt * w11 - o11)
            f12 = o12 + weight * (felt * w12 - o12)
            f22 = o22 + weight * (felt * w22 - o22)
            c = o22 / f22
            b11, b12, b22 = c * f11, c * f12, o22
            gain = self.wearer.capacity * (1.0 + self.wearer.params.internal_model_error)
            e11, e12, e22 = gain * (f11 - b11), gain * (f12 - b12), gain * (f22 - b22)
            tau0 = b11 * u[0] + b12 * u[1] + e11 * accel[0] + e12 * accel[1]
            tau1 = b12 * u[0] + b22 * u[1] + e12 * accel[0] + e22 * accel[1]
        else:
            tau0 = o11 * u[0] + o12 * u[1]
            tau1 = o12 * u[0] + o22 * u[1]
        limit = self._strength_nm
        return max(-limit, min(limit, tau0)), max(-limit, min(limit, tau1))

    def _measurement(self) -> RaupexMeasurement:
        return RaupexMeasurement(
            self._theta_r_arr,
            self._dtheta_r_arr,
            np.array(self._theta_o),
            np.array(self._dtheta_o),
            self._quasi,
        )

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        if not running or not self._running:
            self._tau_cmd = (0.0, 0.0)
            if self._idle_hold is not None:
                hold = self._hold(self._idle_hold)
                self._tau_cmd = hold.values
                return hold
            return _DISABLED
        self._update_params()
        cmd = self._poc.step(self._measurement(), self.control_dt_s)
        self._command = cmd
        if cmd.setpoint is not None:
            sp = cmd.setpoint
            self._last_setpoint = (float(sp.theta_rad[0]), float(sp.theta_rad[1]))
            self._last_setpoint_rate = (float(sp.dtheta_rad_s[0]), float(sp.dtheta_rad_s[1]))
            if sp.finished:
                if self._seq_index < len(self._fsm_sequence) - 1:
                    self._seq_index += 1
                    self._poc.set_exercise(self._fsm_sequence[self._seq_index])
                elif self._plan.intention is None:
                    self._finished = True
        if (
            self._plan.intention is not None
            and self._exercise_time >= self._plan.intention.duration_s
        ):
            self._finished = True
        tau0, tau1 = cmd.torque_nm.tolist()
        self._tau_cmd = (tau0, tau1)
        return ActuatorCommand((tau0, tau1), _EFFORT, enabled=True)

    def _repetitions_done(self) -> int:
        """Runs of the exercise completed: state machines played to their end (each entry of
        the sequence is one repetition), or, for the random intention, 1 once it is over."""
        if self._plan.intention is not None:
            return int(self._finished)
        return self._seq_index + int(self._finished)

    def _update_params(self) -> None:
        # The ParamTable hands out the same view until a value changes.
        view = self.params.in_force()
        if view is self._params_view:
            return
        self._params_view = view
        p = self.params
        values = tuple(p[n] for n in _IMPEDANCE_PARAM_NAMES.values())
        if values != self._impedance_values:
            self._impedance_values = values
            self._poc.set_impedance_params(self._impedance_params())
        threshold = p["mode_threshold_n"]
        if threshold != self._threshold_in_use:
            self._threshold_in_use = threshold
            self._poc.selector.set_params(self._selector_params())

    def _hold(self, posture: tuple[float, float]) -> ActuatorCommand:
        """PD on the encoders towards ``posture`` [rad] with gravity compensation (eq. 4)."""
        (kp0, kp1), (kd0, kd1) = self._hold_gains.kp_nm_rad, self._hold_gains.kd_nms_rad
        t0, t1 = self._theta_r
        v0, v1 = self._dtheta_r
        g0, g1 = gravity_torque_pair(t0, t1, self.chain)
        tau = (kp0 * (posture[0] - t0) - kd0 * v0 + g0, kp1 * (posture[1] - t1) - kd1 * v1 + g1)
        return ActuatorCommand(tau, _EFFORT, enabled=True)

    def hold_command(self) -> ActuatorCommand | None:
        """Posture hold: at the posture latched when the trip stopped the controller, or (on the
        trip's own tick) at the present one, so the hold starts without a step."""
        return self._hold(self._idle_hold if self._idle_hold is not None else self._theta_r)

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        """Per group the reading nearest its limit (the supervisor trips on any beyond it, so
        the worst of a group decides; the reason names the joint or cuff).

        Order: torque-off readings first, so that when several are beyond their limits in one
        tick the most severe reaction is the one latched.
        """
        sw = self._switches
        switch = _SWITCH_OPEN
        for i in range(3):
            if sw[i]:
                switch = _SWITCH_CLOSED[i]
                break
        (un, ua), (fn, fa) = self._cuff_raw
        upper, fore = math.hypot(un, ua), math.hypot(fn, fa)
        limit_n = self.params["interaction_force_limit_n"]
        force = (
            SafetyReading("upper-arm cuff force", upper, limit_n, "N", "torque_off")
            if upper >= fore
            else SafetyReading("forearm cuff force", fore, limit_n, "N", "torque_off")
        )
        t0, t1 = math.degrees(self._theta_r[0]), math.degrees(self._theta_r[1])
        ext, flex, elbow = self._soft_deg
        # Penetration into each soft-limit zone [deg] (> 0 beyond); the largest decides.
        zone = max((ext - t0, 0), (t0 - flex, 1), (t1 - elbow, 2))
        soft = (
            SafetyReading("shoulder extension", min(t0, 0.0), -ext, "deg", "hold"),
            SafetyReading("shoulder flexion", max(t0, 0.0), flex, "deg", "hold"),
            SafetyReading("elbow flexion", t1, elbow, "deg", "hold"),
        )[zone[1]]
        limit_deg = self.params["tracking_error_limit_deg"]
        e0 = math.degrees(self._theta_o[0]) - t0
        e1 = math.degrees(self._theta_o[1]) - t1
        wearer = (
            SafetyReading("shoulder robot-wearer error", e0, limit_deg, "deg", "hold")
            if abs(e0) >= abs(e1)
            else SafetyReading("elbow robot-wearer error", e1, limit_deg, "deg", "hold")
        )
        v0, v1 = (math.degrees(v) for v in self._dtheta_r)
        limit_speed = self.params["joint_speed_limit_deg_s"]
        speed = (
            SafetyReading("shoulder speed", v0, limit_speed, "deg/s", "hold")
            if abs(v0) >= abs(v1)
            else SafetyReading("elbow speed", v1, limit_speed, "deg/s", "hold")
        )
        cmd = self._command
        if not (self._running and cmd is not None and cmd.setpoint is not None):
            return (switch, force, soft, wearer, speed)
        sp0, sp1 = cmd.setpoint.theta_rad.tolist()
        s0, s1 = math.degrees(sp0) - t0, math.degrees(sp1) - t1
        setpoint = (
            SafetyReading("shoulder set-point error", s0, limit_deg, "deg", "hold")
            if abs(s0) >= abs(s1)
            else SafetyReading("elbow set-point error", s1, limit_deg, "deg", "hold")
        )
        return (switch, force, soft, wearer, speed, setpoint)

    def actuate(self, command: ActuatorCommand) -> None:
        d = self.data
        self._drives_enabled = command.enabled
        if not command.enabled:
            self._idle_hold = None
            self._applied = (0.0, 0.0)
        else:
            self._applied = (float(command.values[0]), float(command.values[1]))
        d.ctrl[self._act[0]] = self._applied[0]
        d.ctrl[self._act[1]] = self._applied[1]

    def advance(self) -> None:
        m, d = self.model, self.data
        for _ in range(self._substeps):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        self._ticks += 1

    def applied_efforts(self) -> tuple[float, ...]:
        """Joint torque of each drive [N m] (0 when disabled)."""
        return self._applied

    def signals(self) -> dict[str, float]:
        d = self.data
        cmd = self._command
        fsm = self._poc.state_machine
        target = fsm.exercise.states[fsm.state_index].target_rad
        p = self.params
        (un, ua), (fn, fa) = self._cuff_raw
        q = self._quasi
        wq, wd = self._wearer_qpos, d.qpos
        return {
            "theta_robot_shoulder_rad": self._theta_r[0],
            "theta_robot_elbow_rad": self._theta_r[1],
            "theta_wearer_shoulder_rad": self._theta_o[0],
            "theta_wearer_elbow_rad": self._theta_o[1],
            "theta_robot_shoulder_true_rad": self._theta_r_true[0],
            "theta_robot_elbow_true_rad": self._theta_r_true[1],
            "theta_wearer_shoulder_true_rad": float(wd[wq[0]]),
            "theta_wearer_elbow_true_rad": float(wd[wq[1]]),
            "dtheta_robot_shoulder_rad_s": self._dtheta_r[0],
            "dtheta_robot_elbow_rad_s": self._dtheta_r[1],
            "setpoint_shoulder_rad": self._last_setpoint[0],
            "setpoint_elbow_rad": self._last_setpoint[1],
            "target_shoulder_rad": target[0],
            "target_elbow_rad": target[1],
            "intention_shoulder_rad": self._plan_target[0],
            "intention_elbow_rad": self._plan_target[1],
            "interaction_upper_n": float(q[0, 0]),
            "interaction_lower_n": float(q[1, 0]),
            "cuff_force_upper_n": math.hypot(un, ua),
            "cuff_force_lower_n": math.hypot(fn, fa),
            "mean_interaction_force_n": cmd.mean_force_n if cmd is not None else 0.0,
            "fsm_state": float(fsm.state_index),
            "repetition": float(
                fsm.repetition
                if self._plan.intention is None
                else self._plan.intention.repetition_at(self._exercise_time)
            ),
            "exercise_index": float(self._seq_index),
            "repetitions": float(self._repetitions_done()),
            "exercise_finished": 1.0 if self._finished else 0.0,
            "exercise_time_s": self._exercise_time,
            "mode_active": 1.0 if self._poc.selector.mode == "active" else 0.0,
            "passive_weight": cmd.passive_weight if cmd is not None else 0.0,
            "j_shoulder_kgm2": p["j_shoulder_kgm2"],
            "j_elbow_kgm2": p["j_elbow_kgm2"],
            "d_shoulder_nm_s_rad": p["d_shoulder_nm_s_rad"],
            "d_elbow_nm_s_rad": p["d_elbow_nm_s_rad"],
            "k_shoulder_nm_rad": p["k_shoulder_nm_rad"],
            "k_elbow_nm_rad": p["k_elbow_nm_rad"],
            "tau_cmd_shoulder_nm": self._tau_cmd[0],
            "tau_cmd_elbow_nm": self._tau_cmd[1],
            "tau_wearer_shoulder_nm": self._tau_wearer[0],
            "tau_wearer_elbow_nm": self._tau_wearer[1],
            "limit_switch_shoulder_extension": self._switches[0],
            "limit_switch_shoulder_flexion": self._switches[1],
            "limit_switch_elbow_flexion": self._switches[2],
            "limit_switch_elbow_home": self._switches[3],
        }

    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()


__all__ = ["ExercisePlan", "JointMove", "RandomIntention", "Raupex"]
