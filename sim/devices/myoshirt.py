"""The Myoshirt exosuit device: plant, sensors, wearer and its DF/DFF/IF controllers.

Variants: ``wearable`` (the suit on a simulated person following an elevation reference, the
force reference from the GA estimator) and ``testbench`` (anchors on a rigid frame, the force
reference a profile of eq. 15-17). Controllers see only the measurements: the load cell (1 kHz),
the IMU elevation (400 Hz) and the motor encoder.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import mujoco
import numpy as np

from sim.anthropometry import Arm, arm_of, scaled_arm
from sim.control.filters import LowPass, RateEstimator
from sim.control.ga_estimator import AnchorGeometry, GaEstimator, gravity_torque, lever_arm, tendon_length
from sim.control.myoshirt import (
    DirectForce,
    DirectForceFriction,
    DriveRequest,
    ForceGains,
    ForceInput,
    IndirectForce,
)
from sim.devices import myoshirt_model as mdl
from sim.devices.base import Device, DeviceError
from sim.params import ParamSpec, ParamTable
from sim.patient import PatientError, PatientProfile, VolitionalTorque
from sim.references import RampProfile, SineSweep, StepProfile, elevation_sweep, force_sine_sweep
from sim.safety import ActuatorCommand, SafetyLimits, SafetyReading

HARNESS = AnchorGeometry(h_m=0.2526, k_m=0.0772, phi_rad=math.radians(15.0))
"""Anchor geometry sized for the 95th-percentile US male (assets/myoshirt/README.md): h is his
upper-arm length minus 5 cm, phi a 15 deg lateral tilt of the acromion anchor, and k solved so
that 100 % support at 90 deg needs 259.5 N (paper II-C). The harness (k, phi) is one size for
every wearer; h follows each wearer's upper arm (the cuff sits 5 cm above the epicondyle)."""

CUFF_ABOVE_ELBOW_M = 0.05

LOAD_CELL_NOISE_N = 0.2
"""Futek LSB200 445 N with A100 amplifier: about 0.05 % of full scale RMS."""
IMU_NOISE_RAD = math.radians(0.3)
"""FSM300 orientation noise (stated estimate, a fraction of its ~1 deg static accuracy)."""
IMU_PERIOD_S = 1.0 / 400.0
ENCODER_COUNTS_PER_MOTOR_REV = 2048  # 512 CPT quadrature
RATE_FILTER_HZ = 10.0
"""IMU-derived elevation rate low-pass, the paper's 10 Hz analysis corner."""
SPOOL_SPEED_FILTER_HZ = 100.0
SPEED_LOOP_INTEGRAL_TIME_S = 0.02
"""ESCON speed-loop integral time (stated estimate), run at 1 kHz beside the P part in MuJoCo."""
TENDON_FORCE_LIMIT_N = 300.0
"""Default trip level: above the drive's 259 N, below the load cell's 445 N capacity."""

STICTION_SPEED_RAD_S = 0.59
STICTION_N = 20.0
COULOMB_N = 10.6


def _gains_specs() -> list[ParamSpec]:
    return [
        ParamSpec("support_pct", 70.0, 0.0, 100.0, "%", "share of the gravity torque tau_g the suit supplies", 2.0),
        ParamSpec("df_kp", 0.5, 0.0, 5.0, "N/N", "DF proportional gain P_DF (eq. 8-9)"),
        ParamSpec("df_ki", 5.0, 0.0, 50.0, "1/s", "DF integral gain I_DF (eq. 8-9)"),
        ParamSpec("dff_kp", 0.5, 0.0, 5.0, "N/N", "DFF proportional gain P_DFF (eq. 8, 10)"),
        ParamSpec("dff_ki", 5.0, 0.0, 50.0, "1/s", "DFF integral gain I_DFF (eq. 8, 10)"),
        ParamSpec("if_kp", 1.7, 0.0, 10.0, "rad/s/(N m)", "IF admittance gain P_IF (eq. 12-13)"),
        ParamSpec("if_ki", 12.0, 0.0, 100.0, "rad/s/(N m s)", "IF admittance integral gain I_IF (eq. 12-13)"),
        ParamSpec("if_ks", 3.5, 0.0, 10.0, "-", "IF velocity feed-forward K_s (eq. 14)"),
        ParamSpec("tendon_force_limit_n", TENDON_FORCE_LIMIT_N, 5.0, 445.0, "N", "tendon force that trips the supervisor", 0.0),
    ]


class Myoshirt(Device):
    """The Myoshirt on a wearer or on its testbench.

    Args:
        variant: "wearable" or "testbench".
        patient: wearer profile (ignored on the testbench).
        mode: initial controller.
    """

    name: ClassVar[str] = "myoshirt"
    modes: ClassVar[tuple[str, ...]] = ("unpowered", "DF", "DFF", "IF")
    variants = ("wearable", "testbench")

    def __init__(self, variant: str = "wearable", patient: PatientProfile | None = None, mode: str = "IF") -> None:
        super().__init__()
        if variant not in self.variants:
            raise DeviceError(f"variant must be one of {list(self.variants)}, got {variant!r}")
        self.variant = variant
        self.plant = mdl.Plant()
        self.actuator_names = ("motor",)
        self.params = ParamTable(_gains_specs())
        self.limits = SafetyLimits(
            effort_limits=(self.plant.force_limit_n,),
            velocity_limits=(self.plant.max_spool_speed_rad_s,),
            deadline_s=0.010,
        )
        self.patient = patient or PatientProfile()
        self._exercise: dict[str, Any] = {"kind": "sine", "frequency_hz": 0.25, "amplitude_deg": 40.0, "offset_deg": 50.0}
        if variant == "testbench":
            self._exercise = {"kind": "ramp"}
        self._build()
        self.set_mode(mode)

    # -- model ------------------------------------------------------------------------------------
    def _build(self) -> None:
        estimate = arm_of(self.patient.person)
        self.estimated_arm: Arm = estimate
        factor = 1.0 + self.patient.body_error
        self.true_arm: Arm = scaled_arm(estimate, factor, 1.0)
        h = max(0.12, estimate.upper_arm.length_m - CUFF_ABOVE_ELBOW_M)
        self.geometry = AnchorGeometry(h, HARNESS.k_m, HARNESS.phi_rad)
        if self.variant == "wearable":
            self._xml = mdl.wearable_xml(self.true_arm, self.geometry, self.plant)
        else:
            self._xml = mdl.testbench_xml(self.geometry, self.plant)
        self.model = mujoco.MjModel.from_xml_string(self._xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._spool_dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, mdl.SPOOL_JOINT)]
        self._spool_qpos = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, mdl.SPOOL_JOINT)]
        self._tendon = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, mdl.TENDON)
        self._act_current = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, mdl.DRIVE_CURRENT)
        self._act_speed = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, mdl.DRIVE_SPEED)
        self._stiffness = float(m.tendon_stiffness[self._tendon])
        self._rest_m = float(m.tendon_lengthspring[self._tendon, 1])
        self._substeps = max(1, round(self.control_dt_s / m.opt.timestep))
        if self.variant == "wearable":
            self._shoulder_qpos = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, mdl.SHOULDER_JOINT)]
            self._shoulder_dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, mdl.SHOULDER_JOINT)]
            self._act_human = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, mdl.HUMAN_SHOULDER)
        # Capstan: friction grows with the tension on the sheath, T (e^(mu wrap) - 1); eq. 11
        # was identified at a 0.5 kg load, so its constants minus that load's capstan share
        # are the tension-independent part (sheath preload, liner drag).
        wrap = self.plant.wrap_wearable_rad if self.variant == "wearable" else self.plant.wrap_testbench_rad
        self._capstan = math.exp(self.plant.friction_coefficient * wrap) - 1.0
        ident = self.plant.identification_load_n * self._capstan
        self._stiction_base = STICTION_N - ident
        self._coulomb_base = COULOMB_N - ident

    @property
    def model_xml(self) -> str:
        return self._xml

    # -- configuration ----------------------------------------------------------------------------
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
        self._reference_of(exercise)

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._reference_of(exercise)
        self._exercise = dict(exercise)
        self._reference = self._reference_of(self._exercise)

    def _reference_of(self, ex: Mapping[str, Any]) -> Any:
        kind = ex.get("kind")
        testbench_kinds = ("step", "ramp", "force_sweep")
        wearable_kinds = ("sine", "sweep")
        valid = testbench_kinds if self.variant == "testbench" else wearable_kinds
        if kind not in valid:
            raise DeviceError(f"exercise.kind must be one of {list(valid)} on the {self.variant}, got {kind!r}")

        def number(name: str, default: float, lo: float, hi: float) -> float:
            value = ex.get(name, default)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (lo <= value <= hi):
                raise DeviceError(f"exercise.{name} must be a number within {lo}..{hi}, got {value!r}")
            return float(value)

        def frequencies() -> tuple[float, ...]:
            values = ex.get("frequencies_hz")
            if not isinstance(values, list) or not values or len(values) > 100:
                raise DeviceError("exercise.frequencies_hz must be a list of 1..100 frequencies")
            for f in values:
                if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0.01 <= f <= 5.0):
                    raise DeviceError(f"exercise.frequencies_hz entries must be within 0.01..5 Hz, got {f!r}")
            return tuple(float(f) for f in values)

        periods = int(number("periods", 5, 1, 100))
        if kind == "step":
            return StepProfile(periods=periods if "periods" in ex else 10)
        if kind == "ramp":
            return RampProfile()
        if kind == "force_sweep":
            return force_sine_sweep(frequencies(), periods)
        if kind == "sweep":
            return elevation_sweep(frequencies(), periods)
        freq = number("frequency_hz", 0.25, 0.01, 2.0)
        amp = number("amplitude_deg", 40.0, 0.0, 80.0)
        offset = number("offset_deg", 50.0, 0.0, 120.0)
        if offset + amp > 160.0 or offset - amp < -5.0:
            raise DeviceError("exercise: offset_deg +- amplitude_deg must stay within -5..160 deg")
        return SineSweep((freq,), math.radians(offset), math.radians(amp), periods=10**6 // max(1, round(1 / freq)), lead_in_s=0.0)

    @property
    def reference(self) -> Any:
        return self._reference

    @property
    def controller_name(self) -> str:
        return self.mode

    def status_extra(self) -> dict[str, Any]:
        return {"variant": self.variant, "exercise": self._exercise, "patient_profile": self.patient.to_dict()}

    # -- lifecycle --------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._sensor_rng = np.random.default_rng(seeds[0])
        self._reference = self._reference_of(self._exercise)
        mujoco.mj_resetData(self.model, self.data)
        theta0 = 0.0
        if self.variant == "wearable":
            theta0 = float(self._reference.value(0.0))
            self.data.qpos[self._shoulder_qpos] = theta0
            inertia = np.array([self.true_arm.extended_inertia_about_shoulder_kgm2])
            self.wearer = VolitionalTorque(inertia, self.patient.impairment, self.control_dt_s, np.random.default_rng(seeds[1]))
            self.wearer.reset(np.array([theta0]))
        # Pre-wind the cable to the reference force's start so a run does not begin with slack.
        mujoco.mj_forward(self.model, self.data)
        self.model.opt.disableactuator = (1 << mdl.CURRENT_GROUP) | (1 << mdl.SPEED_GROUP)
        self._exercise_t0: float | None = None
        self._exercise_time = 0.0
        self._running = False
        self._imu_next_s = 0.0
        self._imu_sample_s = 0.0
        self._theta_meas = theta0
        self._rate = RateEstimator(RATE_FILTER_HZ, self.control_dt_s)
        self._spool_speed = LowPass(SPOOL_SPEED_FILTER_HZ, self.control_dt_s)
        self._encoder_last: int | None = None
        self._force_meas = 0.0
        self._spool_velocity_meas = 0.0
        self._rate_meas = 0.0
        self._force_ref = 0.0
        self._theta_ref = theta0
        self._tau_b = 0.0
        self._speed_integral = 0.0
        self._request = DriveRequest("effort", 0.0)
        self._enabled = False
        self._controllers: dict[str, Any] = {}
        self._make_controllers()

    def _make_controllers(self) -> None:
        p, f_max, v_max = self.params, self.plant.force_limit_n, self.plant.max_spool_speed_rad_s
        self._controllers = {
            "DF": DirectForce(ForceGains(p["df_kp"], p["df_ki"]), f_max),
            "DFF": DirectForceFriction(ForceGains(p["dff_kp"], p["dff_ki"]), f_max),
            "IF": IndirectForce(ForceGains(p["if_kp"], p["if_ki"]), p["if_ks"], v_max),
        }

    def activate(self) -> None:
        self._running = True
        for controller in self._controllers.values():
            controller.reset()

    def deactivate(self) -> None:
        self._running = False
        for controller in self._controllers.values():
            controller.reset()
        self._speed_integral = 0.0

    def set_mode(self, mode: str) -> None:
        super().set_mode(mode)
        if self.variant == "wearable":
            # Unpowered means wearing cuffs and sensors without the tendon (paper II-F): the
            # tendon is unhooked, so a limp drive does not drag on the arm.
            self.model.tendon_stiffness[self._tendon] = 0.0 if mode == "unpowered" else self._stiffness

    # -- the tick -----------------------------------------------------------------------------------
    def _tension_true(self) -> float:
        stretch = self.data.ten_length[self._tendon] - self._rest_m
        return self.model.tendon_stiffness[self._tendon] * stretch if stretch > 0.0 else 0.0

    def sense(self, t_s: float) -> None:
        d, rng = self.data, self._sensor_rng
        self._force_meas = self._tension_true() + LOAD_CELL_NOISE_N * rng.standard_normal()
        counts_per_m = ENCODER_COUNTS_PER_MOTOR_REV * self.plant.gear_ratio / (2 * math.pi * self.plant.spool_radius_m)
        counts = int(math.floor(d.qpos[self._spool_qpos] * counts_per_m))
        if self._encoder_last is None:
            self._encoder_last = counts
        spool_rate = (counts - self._encoder_last) / counts_per_m / self.control_dt_s / self.plant.spool_radius_m
        self._encoder_last = counts
        self._spool_velocity_meas = self._spool_speed.step(spool_rate)
        if self.variant == "wearable":
            if t_s + 1e-9 >= self._imu_next_s:
                self._theta_meas = float(d.qpos[self._shoulder_qpos]) + IMU_NOISE_RAD * rng.standard_normal()
                self._imu_sample_s = t_s
                self._imu_next_s += IMU_PERIOD_S
            self._rate_meas = self._rate.step(self._theta_meas, self._imu_sample_s)

    def _exercise_clock(self) -> float:
        return self._exercise_time

    def drive_wearer(self, t_s: float) -> None:
        if self._running:
            self._exercise_time += self.control_dt_s
        if self.variant != "wearable":
            return
        d = self.data
        lag = self.wearer.params.anticipation_error_s
        t_ex = max(0.0, self._exercise_time - lag)
        self._theta_ref = self._reference.value(self._exercise_time)
        theta = float(d.qpos[self._shoulder_qpos])
        gravity = gravity_torque(theta, self.true_arm.mass_kg, self.true_arm.extended_com_m)
        tau = self.wearer.step(
            np.array([theta]),
            np.array([d.qvel[self._shoulder_dof]]),
            np.array([self._reference.value(t_ex)]),
            np.array([self._reference.rate(t_ex)]),
            np.array([gravity]),
        )
        self._tau_b = float(tau[0])
        d.ctrl[self._act_human] = self._tau_b

    def _reference_force(self) -> float:
        if self.variant == "testbench":
            return self._reference.value(self._exercise_time) if self._running else 0.0
        support = self.params["support_pct"] / 100.0
        arm = self.estimated_arm
        estimator = GaEstimator(arm.mass_kg, arm.extended_com_m, self.geometry, support)
        return estimator.reference_force(self._theta_meas)

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        self._force_ref = self._reference_force()
        controller = self._controllers.get(self.mode)
        if not running or controller is None:
            self._request = DriveRequest("effort", 0.0)
            return ActuatorCommand((0.0,), ("effort",), enabled=False)
        self._update_gains()
        theta = self._theta_meas if self.variant == "wearable" else math.pi / 2
        x = ForceInput(
            reference_n=self._force_ref,
            measured_n=self._force_meas,
            spool_velocity_rad_s=self._spool_velocity_meas,
            elevation_rate_rad_s=self._rate_meas,
            lever_arm_m=lever_arm(theta, self.geometry),
        )
        self._request = controller.step(x, self.control_dt_s)
        return ActuatorCommand((self._request.value,), (self._request.kind,), enabled=True)

    def _update_gains(self) -> None:
        p, c = self.params, self._controllers
        c["DF"].pi.kp, c["DF"].pi.ki = p["df_kp"], p["df_ki"]
        c["DFF"].pi.kp, c["DFF"].pi.ki = p["dff_kp"], p["dff_ki"]
        c["IF"].pi.kp, c["IF"].pi.ki = p["if_kp"], p["if_ki"]
        c["IF"].feedforward_gain = p["if_ks"]

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        return (SafetyReading("tendon force", self._force_meas, self.params["tendon_force_limit_n"], "N"),)

    def actuate(self, command: ActuatorCommand) -> None:
        m, d = self.model, self.data
        self._enabled = command.enabled
        if not command.enabled:
            m.opt.disableactuator = (1 << mdl.CURRENT_GROUP) | (1 << mdl.SPEED_GROUP)
            d.ctrl[self._act_current] = 0.0
            d.ctrl[self._act_speed] = 0.0
            d.act[:] = 0.0
            self._speed_integral = 0.0
            return
        value = command.values[0]
        if command.kinds[0] == "effort":
            m.opt.disableactuator = 1 << mdl.SPEED_GROUP
            d.ctrl[self._act_current] = value
            self._speed_integral = 0.0
        else:
            m.opt.disableactuator = 1 << mdl.CURRENT_GROUP
            # PI speed loop: P inside MuJoCo's implicit step, I here at 1 kHz, bounded so the
            # speed set point stays within the drive's range.
            self._speed_integral += (value - self._spool_velocity_meas) * self.control_dt_s / SPEED_LOOP_INTEGRAL_TIME_S
            v_max = self.plant.max_spool_speed_rad_s
            self._speed_integral = max(-v_max, min(v_max, self._speed_integral))
            d.ctrl[self._act_speed] = max(-v_max, min(v_max, value + self._speed_integral))

    def advance(self) -> None:
        m, d = self.model, self.data
        tension = self._tension_true()
        speed = abs(d.qvel[self._spool_dof]) / self.plant.spool_radius_m
        base = self._stiction_base if speed <= STICTION_SPEED_RAD_S else self._coulomb_base
        m.dof_frictionloss[self._spool_dof] = base + tension * self._capstan
        for _ in range(self._substeps):
            mujoco.mj_step(m, d)

    def applied_efforts(self) -> tuple[float, ...]:
        """Drive force at the cable [N] (0 when disabled)."""
        if not self._enabled:
            return (0.0,)
        d = self.data
        if self.model.opt.disableactuator & (1 << mdl.SPEED_GROUP):
            return (float(d.actuator_force[self._act_current]),)
        return (float(d.actuator_force[self._act_speed]) / self.plant.spool_radius_m,)

    def signals(self) -> dict[str, float]:
        d = self.data
        effort = self.applied_efforts()[0]
        current = effort * self.plant.spool_radius_m / (self.plant.torque_constant_nm_a * self.plant.gear_ratio * self.plant.gear_efficiency)
        out = {
            "force_ref_n": self._force_ref,
            "force_meas_n": self._force_meas,
            "force_true_n": self._tension_true(),
            "spool_velocity_rad_s": self._spool_velocity_meas,
            "motor_current_a": current,
            "drive_request": self._request.value,
            "exercise_time_s": self._exercise_time,
        }
        if self.variant == "wearable":
            theta = float(d.qpos[self._shoulder_qpos])
            out.update(
                theta_rad=theta,
                theta_meas_rad=self._theta_meas,
                theta_ref_rad=self._theta_ref,
                theta_rate_meas_rad_s=self._rate_meas,
                tau_b_nm=self._tau_b,
                tau_g_nm=gravity_torque(theta, self.true_arm.mass_kg, self.true_arm.extended_com_m),
                tendon_length_m=tendon_length(theta, self.geometry),
            )
        return out

    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()
