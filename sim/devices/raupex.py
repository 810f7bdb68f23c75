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

The simulated wearer (their arm's dynamics and voluntary torques, a person familiarised with
the device) is :mod:`sim.devices.raupex_wearer`; every tick the device drives the wearer's
shoulder and elbow hinges with it, towards the set point the state machine shows or the
wearer's own random intention, and keeps them relaxed in a ``relaxed`` exercise.

Exercises (``select_exercise``; the engine validates first, :meth:`Raupex.validate_exercise`
raises :class:`~sim.devices.base.DeviceError` naming the field): the request forms, the random
intention and the parsing into an :class:`~sim.devices.raupex_exercise.ExercisePlan` are
:mod:`sim.devices.raupex_exercise`; the device keeps the selected plan and plays it back.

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

Safety readings (docs/safety.md): limit switches and cuff force (torque off), soft joint limits 2.5
deg before the stops, robot-wearer error and set-point error (weighted by the active mode's share of
the torque) above 10 deg (hold: a PD on the encoders at the posture when tripped, with gravity
compensation, :meth:`Raupex.hold_command`); drive limits 44.8 / 32.5 N m are clamped and reported by
the supervisor; deadline 10 ms (hold).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

import mujoco
import numpy as np

from sim.anthropometry import scaled_arm
from sim.control.filters import LowPass
from sim.control.kalman import ConstantVelocityKalman, KalmanConfig
from sim.control.raupex_dynamics import (
    ACTUATED_RANGE_DEG,
    JOINT_GEAR_RATIO,
    JOINT_TORQUE_LIMIT_NM,
    FrictionParams,
    cuff_joint_stiffness,
    gravity_torque_pair,
    quasi_interaction_force,
)
from sim.control.raupex_exercises import (
    DEFAULT_EXERCISE_FILE,
    ExerciseError,
    ExerciseLibrary,
    ExerciseStateMachine,
    load_exercises,
)
from sim.control.raupex_impedance import (
    IMPEDANCE_PARAM_SPECS,
    FilteredDerivative,
    ImpedanceParams,
    RangeWalls,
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
from sim.devices.raupex_exercise import ExercisePlan, fsm_duration_s, plan_exercise
from sim.devices.raupex_wearer import (
    ArmDynamics,
    ImpedanceCoupling,
    TargetHoldEffort,
    make_volition,
    measured_arm,
    volitional_torque,
)
from sim.params import ParamSpec, ParamTable
from sim.patient import ComputedTorqueVolition, PatientError, PatientProfile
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
LINK_MISFIT_M = 0.005
"""Largest difference of a robot link from the wearer's segment that ``link_misfit`` lets pass
[m] (stated estimate). An upper-arm misfit d turns the forearm against its link by up to
atan(d / 0.15 m) in flexed postures (assets/raupex/README.md, Kinematic misalignment): operator
D's 18 mm (Table 4's 308 mm on the 290 mm slider) 6.8 deg, 5 mm 1.9 deg, a fifth of the
robot-wearer interrupt."""
LIMIT_SWITCH_MARGIN_DEG = 1.0
"""Magnetic switches close within 1 deg of a mechanical stop (stated estimate, Fig. 4c)."""
SOFT_LIMIT_MARGIN_DEG = 2.5
"""Soft joint limits of the supervisor: 2.5 deg inside the stops, outside every exercise target
(>= 5 deg inside, exercises.toml) plus the 2-5 % overshoot of sec. 4.2 on moves up to 50 deg.
None at elbow extension: the elbow's rest (0 deg) is its home on that stop."""
RANGE_WALL_MARGIN_DEG = 5.0
"""The passive mode's range walls (raupex_impedance.RangeWalls) stand 5 deg inside the stops,
at the edge of the exercise library's limit points and 2.5 deg before the soft limits. None at
elbow extension, as for the soft limits."""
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
DEADLINE_S = 0.010
"""Response timeout (sec. 3.2, which gives no value) [s]: a tick this late trips a hold. The
drives hold their last torque meanwhile. Ten 1 kHz periods, as on the other two devices: the
tracking PD's fastest mode on the robot's own inertia (cuffs infinitely soft, the fastest case)
is 59-121 1/s over the exercises' postures (tested), so within 10 ms it acts at most 1.2 times
unobserved; the cable exoskeleton's rule allows twice (16 ms here). The passive mode's
impedance and force loop is not linearised for this."""
BLEND_TIME_S = 0.5
"""Duration of a bumpless mode blend (the controller default, raupex_mode.py)."""
DEFAULT_EXERCISE = "Ex_11"
_TWO_PI = 2.0 * math.pi
_EFFORT: tuple[Literal["effort"], Literal["effort"]] = ("effort", "effort")
_DISABLED = ActuatorCommand((0.0, 0.0), _EFFORT, enabled=False)
_SWITCH_OPEN = SafetyReading("limit switch", 0.0, 0.5, "", "torque_off")
_SWITCH_CLOSED = tuple(
    SafetyReading(f"{where} limit switch", 1.0, 0.5, "", "torque_off")
    for where in ("shoulder extension", "shoulder flexion", "elbow flexion")
)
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
    "range_walls": bool,
}


class Raupex(Device):
    """RAUPEX worn by a simulated person.

    Args:
        patient: wearer profile (default: :class:`~sim.patient.PatientProfile()`).
        mode: initial mode, one of ``modes``.
        **options: ``exercise_file`` (path of an exercise library, default
            assets/raupex/exercises.toml), ``cuff_stiffness_n_m`` (200..20000, default 2000),
            ``passive_joints`` (bool, default True: passive abduction and wrist hinges),
            ``fit_links`` (bool, default True: the slider links set to the wearer's segment
            lengths, Table 2 range), ``sensor_noise`` (bool, default True), ``range_walls``
            (bool, default True: the passive mode's virtual walls ``RANGE_WALL_MARGIN_DEG``
            inside the stops; off leaves the soft limits alone at the range's edge).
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
        self._plan = plan_exercise(self._request, self.library, self._reset_seed)
        self._fsm_sequence = self._plan.sequence or ()
        self._build()
        self.set_mode(mode)
        self.reset(0)

    # -- model --------------------------------------------------------------------------------------
    def _build(self) -> None:
        estimate = measured_arm(self.patient)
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
        wall = RANGE_WALL_MARGIN_DEG
        self._range_walls = (
            RangeWalls(
                (math.radians(lo_s + wall), None),
                (math.radians(hi_s - wall), math.radians(hi_e - wall)),
            )
            if self._options.get("range_walls", True)
            else None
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
        plan_exercise(exercise, self.library, self._reset_seed)

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._plan = plan_exercise(exercise, self.library, self._reset_seed)
        self._request = dict(exercise)
        if self._plan.sequence is not None:
            self._fsm_sequence = self._plan.sequence
        self._start_exercise()

    def planned_duration_s(self) -> float:
        """Nominal duration of the selected exercise [s] (the state machine's from its ramps)."""
        if self._plan.intention is not None:
            return self._plan.intention.duration_s
        return sum(fsm_duration_s(e) for e in self._fsm_sequence)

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
            "setpoint_waiting_s": self._setpoint_waiting_s(fsm),
            "tolerance_deg": math.degrees(fsm.exercise.tolerance_rad),
            "selected_mode": self._poc.selector.mode,
            "patient_profile": self.patient.to_dict(),
            "link_misfit": self._link_misfit(),
        }

    def _link_misfit(self) -> list[dict[str, Any]]:
        """The wearer's segments the robot's links do not match (the sliders of Table 2 stop
        short of them, or ``fit_links`` is off): segment and link length and the slider's
        range [m]. Empty when every link is within ``LINK_MISFIT_M`` of its segment."""
        out = []
        for segment, length, link, reach in (
            (
                "upper arm",
                self.estimated_arm.upper_arm.length_m,
                self.spec.upper_arm_link_m,
                rm.UPPER_ARM_LINK_RANGE_M,
            ),
            (
                "forearm",
                self.estimated_arm.forearm.length_m,
                self.spec.forearm_link_m,
                rm.FOREARM_LINK_RANGE_M,
            ),
        ):
            if abs(length - link) > LINK_MISFIT_M:
                out.append(
                    {"segment": segment, "length_m": length, "link_m": link, "range_m": list(reach)}
                )
        return out

    def _setpoint_waiting_s(self, fsm: ExerciseStateMachine) -> float:
        """How long ``fsm``'s set point has waited at a limit point for the arm to come within
        the exercise's tolerance [s] (a patient who leads in passive mode may never get there).
        0 unless running (the machine is not stepped then), and while the passive mode follows
        the patient's own movement, where the machine's limit points are not the exercise."""
        own_movement_followed = (
            self._plan.intention is not None and self._poc.selector.mode != "active"
        )
        return fsm.waiting_s if self._running and not own_movement_followed else 0.0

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
            guide_in_passive=self._plan.intention is None,
            range_walls=self._range_walls,
        )
        self.wearer: ComputedTorqueVolition = make_volition(
            self.wearer_model,
            self.patient.impairment,
            self.control_dt_s,
            np.random.default_rng(streams[1]),
        )
        self._hold_effort = TargetHoldEffort(self.wearer)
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
        self._plan = plan_exercise(self._request, self.library, self._reset_seed)
        if self._plan.sequence is not None:
            self._fsm_sequence = self._plan.sequence
        self._start_exercise()
        self._sense_now(first=True)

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
            # An Ex exercise goes on in passive mode, led by the patient; the random intention
            # is the patient's own plan, with no exercise to show.
            self._poc.guide_in_passive = self._plan.intention is None
        self._relaxed = self._plan.relaxed
        if hasattr(self, "_hold_effort"):
            self._hold_effort.reset()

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
        if self._finished:
            # A finished exercise (its last state machine, or the random intention's time) is
            # played again from its beginning by the next start.
            self._start_exercise()
        self._poc.reset()
        self._hold_effort.reset()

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
            cmd = self._command
            weight = cmd.passive_weight if (self._running and cmd is not None) else 0.0
            coupling = None
            if weight > 0.0:
                p = self.params
                coupling = ImpedanceCoupling.of(
                    cuff_joint_stiffness(theta[1], self.cuff, self._k_cuff),
                    (p["k_shoulder_nm_rad"], p["k_elbow_nm_rad"]),
                    p["force_kp"],
                )
            tau = volitional_torque(
                self.wearer,
                self.wearer_model,
                self.worn_model,
                theta,
                dtheta,
                target,
                rate,
                accel,
                weight,
                coupling,
                self._hold_effort,
                self._running and intention is None and abs(rate[0]) + abs(rate[1]) < 1e-9,
                self.control_dt_s,
            )
        self._tau_wearer = tau
        d.ctrl[self._act_wearer[0]] = tau[0]
        d.ctrl[self._act_wearer[1]] = tau[1]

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
            self._last_setpoint_rate = (0.0, 0.0)  # the set point stands still meanwhile
            if self._idle_hold is not None:
                hold = self._hold(self._idle_hold)
                hold0, hold1 = hold.values
                self._tau_cmd = (hold0, hold1)
                return hold
            return _DISABLED
        self._update_params()
        cmd = self._poc.step(self._measurement(), self.control_dt_s)
        self._command = cmd
        if cmd.guide is not None:
            sp = cmd.guide
            self._last_setpoint = (float(sp.theta_rad[0]), float(sp.theta_rad[1]))
            self._last_setpoint_rate = (float(sp.dtheta_rad_s[0]), float(sp.dtheta_rad_s[1]))
            if sp.finished:
                if self._seq_index < len(self._fsm_sequence) - 1:
                    self._seq_index += 1
                    self._poc.set_exercise(self._fsm_sequence[self._seq_index])
                elif self._plan.intention is None:
                    self._finished = True
        else:
            # The state machine waits (passive mode with the random intention): its set point
            # stands still, and the wearer must not read the last ramp's rate as the plan's.
            self._last_setpoint_rate = (0.0, 0.0)
        if (
            self._plan.intention is not None
            and self._exercise_time >= self._plan.intention.duration_s
        ):
            self._finished = True
        tau0, tau1 = cmd.torque_nm.tolist()
        self._tau_cmd = (tau0, tau1)
        return ActuatorCommand((tau0, tau1), _EFFORT, enabled=True)

    def _repetitions_done(self) -> int:
        """Repetitions of the exercise completed: those of every sequence entry played and of
        the one under way (its state machine's count), or, for the random intention, the
        movements over (a movement ends when the next begins, the last with the exercise)."""
        if self._plan.intention is not None:
            return self._plan.intention.repetition_at(self._exercise_time) + int(self._finished)
        played = sum(e.repetitions for e in self._fsm_sequence[: self._seq_index])
        return played + self._poc.state_machine.repetition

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

    def _wearer_error_deg(self) -> tuple[float, float]:
        """The measured wearer-robot angle, shoulder and elbow [deg]: inclinometers less
        encoders, what the tracking interrupt watches."""
        return (
            math.degrees(self._theta_o[0] - self._theta_r[0]),
            math.degrees(self._theta_o[1] - self._theta_r[1]),
        )

    def start_refusal(self) -> str | None:
        """A start with the wearer's arm already beyond the tracking limit from the robot
        (it moved on in the cuffs while the robot held) would trip the tracking interrupt on
        its first tick; it is refused with the angle instead."""
        limit_deg = self.params["tracking_error_limit_deg"]
        for joint, error in zip(("shoulder", "elbow"), self._wearer_error_deg(), strict=True):
            if abs(error) > limit_deg:
                return (
                    f"the wearer's {joint} is {abs(error):.1f} deg from the robot's, beyond "
                    f"the {limit_deg:g} deg tracking limit; let the arm settle in the cuffs "
                    "(or check how they are fitted) and start again"
                )
        return None

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        """Per group the reading nearest its limit (the supervisor trips on any beyond it, so
        the worst of a group decides; the reason names the joint or cuff).

        Order: torque-off readings first, so that when several are beyond their limits in one
        tick the most severe reaction is the one latched. While the robot is limp and nothing
        runs (never started, or drives off after a torque-off trip), only those are watched:
        the hold readings guard motion the drives make, and their hold would energise a limp
        robot by itself and lift the arm that came down with it.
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
        if not (self._running or self._drives_enabled):
            return (switch, force)
        if not self._running:
            # Holding after Stop or Pause: the drives hold a posture and make no motion. A
            # wearer who moves on against them (a forearm swinging on in its cuff when a moving
            # robot stops) is watched by the cuff force; the tracking interrupt's hold would
            # only latch the hold already in force and refuse the next Start.
            return (switch, force, soft)
        limit_deg = self.params["tracking_error_limit_deg"]
        e0, e1 = self._wearer_error_deg()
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
        # Weighted by the active mode's share of the torque: over a blend into passive mode the
        # robot follows the wearer, away from a set point it no longer tracks, and the push
        # towards it is that share of an active mode's push. A stall in active mode (share 1)
        # trips as before.
        share = 1.0 - cmd.passive_weight
        s0 = share * (math.degrees(sp0) - t0)
        s1 = share * (math.degrees(sp1) - t1)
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
            "setpoint_rate_shoulder_rad_s": self._last_setpoint_rate[0],
            "setpoint_rate_elbow_rad_s": self._last_setpoint_rate[1],
            "setpoint_waiting_s": self._setpoint_waiting_s(fsm),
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


__all__ = ["Raupex"]
