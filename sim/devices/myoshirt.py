"""The Myoshirt exosuit device: plant, sensors, wearer and its DF/DFF/IF controllers.

Variants: ``wearable`` (the suit on a simulated person following an elevation reference, the
force reference from the GA estimator) and ``testbench`` (anchors on a rigid frame, the force
reference a profile of eq. 15-17). Controllers see only the measurements: the load cell (every
1 kHz tick), the IMU elevation and angular rate (every 2.5 ms, 400 Hz) and the motor encoder.

Each tick the device applies the tendon's viscous part (tension-only Kelvin-Voigt: the
damping force acts only while the tendon is taut and never makes the total tension negative)
through the tendon Jacobian, between MuJoCo's position/velocity stage and its force/integration
stage, so it uses the same kinematics as the elastic part MuJoCo computes itself.

Start-up: at reset the spool is wound until the tendon is just taut, without force, at the
start posture; a run never begins with slack cable to take up.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any, ClassVar

import mujoco
import numpy as np

from sim.anthropometry import Arm, arm_of, scaled_arm
from sim.control.filters import LowPass
from sim.control.ga_estimator import (
    AnchorGeometry,
    GaEstimator,
    gravity_torque,
    lever_arm,
    tendon_length,
)
from sim.control.myoshirt import (
    DirectForce,
    DirectForceFriction,
    DriveRequest,
    ForceGains,
    ForceInput,
    IndirectForce,
)
from sim.devices import myoshirt_model as mdl
from sim.devices.base import Device, DeviceError, parse_patient
from sim.params import ParamSpec, ParamTable
from sim.patient import PatientProfile, VolitionalTorque
from sim.references import RampProfile, SineSweep, StepProfile, elevation_sweep, force_sine_sweep
from sim.safety import ActuatorCommand, SafetyLimits, SafetyReading

HARNESS: AnchorGeometry = mdl.sizing_geometry()
"""Anchor geometry sized for the 95th-percentile US male (assets/myoshirt/README.md): h is his
upper-arm length minus 5 cm, phi a 15 deg lean of the acromion anchor, and k solved so that
100 % support at 90 deg needs 259.5 N (paper II-C). The harness (k, phi) is one size for every
wearer; h follows each wearer's upper arm (the cuff sits 5 cm above the epicondyle). The
testbench uses this geometry as built."""

CUFF_ABOVE_ELBOW_M = mdl.CUFF_ABOVE_ELBOW_M

GAINS: mdl.DesignedGains = mdl.design_gains(mdl.Plant(), HARNESS, arm_of(PatientProfile().person))
"""Default gains from the plant for the default wearer (rules in ``myoshirt_model.design_gains``
and the README); the same gains serve the testbench and every wearer, as in the paper."""

LOAD_CELL_NOISE_N = 0.2
"""Futek LSB200 445 N with A100 amplifier: about 0.05 % of full scale RMS."""
IMU_NOISE_RAD = math.radians(0.05)
"""FSM300 sample-to-sample elevation noise (stated estimate): the fused orientation is
gyro-integrated between gravity corrections, so its short-term noise is far below its ~1 deg
absolute accuracy."""
IMU_PERIOD_S = 1.0 / 400.0
ENCODER_COUNTS_PER_MOTOR_REV = 2048
"""512-line encoder, quadrature (stated estimate for the EC-i 40 with an MILE/ENX encoder)."""
GYRO_NOISE_RAD_S = math.radians(0.2)
"""Per-sample noise of the IMU's angular rate (stated estimate): a consumer MEMS gyroscope's
noise density of about 0.014 deg/s/sqrt(Hz) over the 200 Hz bandwidth of 400 Hz samples.
The controller's elevation rate (eq. 14's theta_a dot) is this rate, sampled with each IMU
sample and held; the paper's 10 Hz filter is its offline analysis filter (II-G), not part of
the control loop."""
SPOOL_SPEED_FILTER_HZ = 100.0
"""Low-pass on the encoder's 1 ms difference quotient (for eq. 11 and the signals)."""
TENDON_FORCE_LIMIT_N = 300.0
"""Default trip level: above the drive's 259 N, below the load cell's 445 N capacity."""

_IDLE_REQUEST = DriveRequest("effort", 0.0)
_IDLE_COMMAND = ActuatorCommand((0.0,), ("effort",), enabled=False)

SINE_RANGES: dict[str, tuple[float, float]] = {
    "frequency_hz": (0.01, 2.0),
    "amplitude_deg": (0.0, 80.0),
    "offset_deg": (0.0, 120.0),
}
"""Accepted range of each field of a sine exercise (frequency [Hz], amplitude and offset [deg];
offset +- amplitude must also stay within -5..160 deg), for the device's check and the
console's form alike."""

_GAIN_NAMES = ("df_kp", "df_ki", "dff_kp", "dff_ki", "if_kp", "if_ki", "if_ks")
_gains_of = operator.itemgetter(*_GAIN_NAMES)


def _gains_specs() -> list[ParamSpec]:
    g = GAINS
    df_rule = "PI zero a decade below the wearer resonance, P for 45 deg phase margin"
    if_rule = "outer crossover a decade below the 40 Hz speed loop on the testbench"
    return [
        ParamSpec(
            "support_pct", 70.0, 0.0, 100.0, "%", "share of gravity torque tau_g supplied", 2.0
        ),
        ParamSpec("df_kp", g.df_kp, 0.0, 5.0, "N/N", f"DF P_DF (eq. 8-9); {df_rule}"),
        ParamSpec("df_ki", g.df_ki, 0.0, 50.0, "1/s", f"DF I_DF (eq. 8-9); {df_rule}"),
        ParamSpec(
            "dff_kp", g.df_kp, 0.0, 5.0, "N/N", "DFF P_DFF (eq. 8, 10); DF's loop, DF's rule"
        ),
        ParamSpec(
            "dff_ki", g.df_ki, 0.0, 50.0, "1/s", "DFF I_DFF (eq. 8, 10); DF's loop, DF's rule"
        ),
        ParamSpec("if_kp", g.if_kp, 0.0, 10.0, "rad/s/(N m)", f"IF P_IF (eq. 12-13); {if_rule}"),
        ParamSpec(
            "if_ki",
            g.if_ki,
            0.0,
            100.0,
            "rad/s/(N m s)",
            "IF I_IF (eq. 12-13); zero a decade below",
        ),
        ParamSpec("if_ks", g.if_ks, 0.0, 10.0, "-", "IF K_s (eq. 14); holds F_ga as the arm moves"),
        ParamSpec(
            "tendon_force_limit_n",
            TENDON_FORCE_LIMIT_N,
            5.0,
            445.0,
            "N",
            "tendon force that trips the supervisor",
            0.0,
        ),
    ]


_EXERCISE_FIELDS: dict[str, tuple[str, ...]] = {
    "step": ("periods",),
    "ramp": (),
    "force_sweep": ("frequencies_hz", "periods"),
    "sweep": ("frequencies_hz", "periods"),
    "sine": ("frequency_hz", "amplitude_deg", "offset_deg", "lead_in_s"),
}
"""The fields each exercise kind reads besides ``kind`` (any other is refused, not ignored)."""


class Myoshirt(Device):
    """The Myoshirt on a wearer or on its testbench.

    Args:
        variant: "wearable" or "testbench".
        patient: wearer profile (ignored on the testbench).
        mode: initial controller, one of ``modes``.
    """

    name: ClassVar[str] = "myoshirt"
    modes: ClassVar[tuple[str, ...]] = ("unpowered", "DF", "DFF", "IF")
    variants = ("wearable", "testbench")

    def __init__(
        self, variant: str = "wearable", patient: PatientProfile | None = None, mode: str = "IF"
    ) -> None:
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
        self._exercise: dict[str, Any] = {
            "kind": "sine",
            "frequency_hz": 0.25,
            "amplitude_deg": 40.0,
            "offset_deg": 50.0,
        }
        if variant == "testbench":
            self._exercise = {"kind": "ramp"}
        self._hooked = True
        self._ready = False
        self._supporting = False
        self._build()
        self.set_mode(mode)

    # -- model ------------------------------------------------------------------------------------
    def _build(self) -> None:
        estimate = arm_of(self.patient.person)
        self.estimated_arm: Arm = estimate
        self.true_arm: Arm = scaled_arm(estimate, 1.0 + self.patient.body_error, 1.0)
        # The arm's aggregate properties are sums over segments; evaluate them once.
        self._arm_mass_kg = self.true_arm.mass_kg
        self._arm_com_m = self.true_arm.extended_com_m
        if self.variant == "wearable":
            self.geometry = mdl.wearer_geometry(estimate, HARNESS)
            self._xml = mdl.wearable_xml(self.true_arm, self.geometry, self.plant)
        else:
            self.geometry = HARNESS
            self._xml = mdl.testbench_xml(self.geometry, self.plant)
        self.model = mujoco.MjModel.from_xml_string(self._xml)
        self.data = mujoco.MjData(self.model)
        m = self.model

        def joint(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        def actuator(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        spool = joint(mdl.SPOOL_JOINT)
        self._spool_dof = int(m.jnt_dofadr[spool])
        self._spool_qpos = int(m.jnt_qposadr[spool])
        self._tendon = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, mdl.TENDON)
        self._act_current = actuator(mdl.DRIVE_CURRENT)
        self._act_speed = actuator(mdl.DRIVE_SPEED)
        self._act_integral = actuator(mdl.DRIVE_SPEED_INTEGRAL)
        self._current_state = int(m.actuator_actadr[self._act_current])
        self._integral_state = int(m.actuator_actadr[self._act_integral])
        damping_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, mdl.TENDON_DAMPING)
        self._damping = float(m.numeric_data[m.numeric_adr[damping_id]])
        self._stiffness = float(m.tendon_stiffness[self._tendon])
        self._rest_m = float(m.tendon_lengthspring[self._tendon, 1])
        # Integral state may lead the spool angle by at most the torque the drive can give.
        self._integral_band = (
            self.plant.force_limit_n
            * self.plant.spool_radius_m
            / float(m.actuator_gainprm[self._act_integral, 0])
        )
        self._substeps = max(1, round(self.control_dt_s / m.opt.timestep))
        self._disabled_all = (1 << mdl.CURRENT_GROUP) | (1 << mdl.SPEED_GROUP)
        r = self.plant.spool_radius_m
        self._counts_per_m = (
            ENCODER_COUNTS_PER_MOTOR_REV * self.plant.gear_ratio / (2 * math.pi * r)
        )
        if self.variant == "wearable":
            shoulder = joint(mdl.SHOULDER_JOINT)
            self._shoulder_qpos = int(m.jnt_qposadr[shoulder])
            self._shoulder_dof = int(m.jnt_dofadr[shoulder])
            self._act_human = actuator(mdl.HUMAN_SHOULDER)
        self._capstan = self.plant.capstan_factor(self.variant)
        self._capstan_paying_out = self.plant.capstan_factor_paying_out(self.variant)
        self._stiction_base, self._coulomb_base = self.plant.friction_base_n(self.variant)
        self._stiction_speed = self.plant.stiction_speed_rad_s
        self._estimator: GaEstimator | None = None
        self._bench_lever_arm_m = lever_arm(math.pi / 2, self.geometry)

    @property
    def model_xml(self) -> str:
        return self._xml

    # -- configuration ----------------------------------------------------------------------------
    def set_patient(self, patient: Mapping[str, Any]) -> None:
        self.patient = parse_patient(patient)
        self._build()
        self.set_mode(self.mode)

    def validate_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._reference_of(exercise)

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._reference = self._reference_of(exercise)
        self._exercise = dict(exercise)
        # A new exercise starts from its beginning, also when chosen during a pause: the old
        # one's time would put the wearer's target at an arbitrary point of the new sine.
        self._exercise_time = 0.0

    def _reference_of(self, ex: Mapping[str, Any]) -> Any:
        kind = ex.get("kind")
        testbench_kinds = ("step", "ramp", "force_sweep")
        wearable_kinds = ("sine", "sweep")
        valid = testbench_kinds if self.variant == "testbench" else wearable_kinds
        if not isinstance(kind, str) or kind not in valid:
            raise DeviceError(
                f"exercise.kind must be one of {list(valid)} on the {self.variant}, got {kind!r}"
            )
        known = ("kind", *_EXERCISE_FIELDS[kind])
        unknown = sorted(set(ex) - set(known))
        if unknown:
            raise DeviceError(
                f"exercise.{unknown[0]} is not a field of a {kind} exercise; its fields: "
                f"{list(known)}"
            )

        def number(name: str, default: float, lo: float, hi: float) -> float:
            value = ex.get(name, default)
            bad = isinstance(value, bool) or not isinstance(value, (int, float))
            if bad or not (lo <= value <= hi):
                raise DeviceError(
                    f"exercise.{name} must be a number within {lo}..{hi}, got {value!r}"
                )
            return float(value)

        def frequencies() -> tuple[float, ...]:
            values = ex.get("frequencies_hz")
            if not isinstance(values, list) or not values or len(values) > 100:
                raise DeviceError("exercise.frequencies_hz must be a list of 1..100 frequencies")
            for f in values:
                if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0.01 <= f <= 5.0):
                    raise DeviceError(
                        f"exercise.frequencies_hz entries must be within 0.01..5 Hz, got {f!r}"
                    )
            return tuple(float(f) for f in values)

        periods_value = ex.get("periods", 5)
        if isinstance(periods_value, bool) or not isinstance(periods_value, int):
            # A count: 2.5 periods used to play 2 without a word.
            raise DeviceError(
                f"exercise.periods must be an integer within 1..100, got {periods_value!r}"
            )
        periods = int(number("periods", 5, 1, 100))
        if kind == "step":
            return StepProfile(periods=periods if "periods" in ex else 10)
        if kind == "ramp":
            return RampProfile()
        if kind == "force_sweep":
            return force_sine_sweep(frequencies(), periods)
        if kind == "sweep":
            return elevation_sweep(frequencies(), periods)
        freq = number("frequency_hz", 0.25, *SINE_RANGES["frequency_hz"])
        amp = number("amplitude_deg", 40.0, *SINE_RANGES["amplitude_deg"])
        offset = number("offset_deg", 50.0, *SINE_RANGES["offset_deg"])
        lead_in = number("lead_in_s", 0.0, 0.0, 30.0)
        if offset + amp > 160.0 or offset - amp < -5.0:
            raise DeviceError("exercise: offset_deg +- amplitude_deg must stay within -5..160 deg")
        periods_forever = 10**6 // max(1, round(1 / freq))
        return SineSweep(
            (freq,), math.radians(offset), math.radians(amp), periods_forever, lead_in_s=lead_in
        )

    @property
    def reference(self) -> Any:
        return self._reference

    @property
    def controller_name(self) -> str:
        return self.mode

    def status_extra(self) -> dict[str, Any]:
        return {
            "variant": self.variant,
            "exercise": self._exercise,
            "patient_profile": self.patient.to_dict(),
        }

    # -- lifecycle --------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        m, d = self.model, self.data
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._sensor_rng = np.random.default_rng(seeds[0])
        self._reference = self._reference_of(self._exercise)
        mujoco.mj_resetData(m, d)
        theta0 = 0.0
        if self.variant == "wearable":
            theta0 = float(self._reference.value(0.0))
            d.qpos[self._shoulder_qpos] = theta0
            arm = self.true_arm
            self.wearer = VolitionalTorque(
                (arm.extended_inertia_about_shoulder_kgm2,),
                self.patient.impairment,
                self.control_dt_s,
                np.random.default_rng(seeds[1]),
                gravity_scale_nm=(gravity_torque(math.pi / 2, arm.mass_kg, arm.extended_com_m),),
            )
            hold = gravity_torque(theta0, self._arm_mass_kg, self._arm_com_m)
            self.wearer.reset((theta0,), (hold,))
            self._anticipation_s = self.wearer.params.anticipation_error_s
            self._tau_b = self.wearer.torque[0]
            d.ctrl[self._act_human] = self._tau_b
        else:
            self._tau_b = 0.0
        # Wind the spool until the tendon is just taut at the start posture (no slack, no force).
        mujoco.mj_forward(m, d)
        d.qpos[self._spool_qpos] += self._rest_m - float(d.ten_length[self._tendon])
        mujoco.mj_forward(m, d)
        m.opt.disableactuator = self._disabled_all
        self._exercise_time = 0.0
        self._running = False
        self._supporting = False
        self._person_hold_rad: float | None = None
        self._imu_next_s = 0.0
        self._theta_meas = theta0
        self._spool_speed = LowPass(SPOOL_SPEED_FILTER_HZ, self.control_dt_s)
        self._encoder_last: int | None = None
        self._force_meas = 0.0
        self._spool_velocity_meas = 0.0
        self._rate_meas = 0.0
        self._force_ref = 0.0
        self._theta_ref = theta0
        self._speed_engaged = False
        self._applied_damping = 0.0
        self._tension = self._tension_now()
        self._ready = True
        self._request = _IDLE_REQUEST
        self._enabled = False
        self._make_controllers()

    def _make_controllers(self) -> None:
        p, f_max, v_max = self.params, self.plant.force_limit_n, self.plant.max_spool_speed_rad_s
        self._controllers: dict[str, Any] = {
            "DF": DirectForce(ForceGains(p["df_kp"], p["df_ki"]), f_max),
            "DFF": DirectForceFriction(ForceGains(p["dff_kp"], p["dff_ki"]), f_max),
            "IF": IndirectForce(ForceGains(p["if_kp"], p["if_ki"]), p["if_ks"], v_max),
        }
        self._gains_in_use = _gains_of(p.in_force())

    def begin_session(self) -> None:
        # The reference from its start: a new session went on mid-cycle, where the last one
        # stopped (and counted its repetitions from there).
        self._exercise_time = 0.0

    def start_refusal(self) -> str | None:
        """A tendon-force limit below the force the exercise's reference asks for.

        Such a session would trip for certain once the arm (or the testbench profile) got
        there, so it is refused before anything moves. The measured force also carries the
        controller's overshoot, so a limit just above the reference's peak can still trip.
        """
        return self.mode_refusal(self.mode)

    def mode_refusal(self, mode: str) -> str | None:
        """The same limit check for ``mode`` taking over a running or paused session (from
        ``unpowered``, whose reference asks for no force, into a force controller)."""
        if mode not in self._controllers:
            return None
        targets = self.params.targets()
        limit = targets["tendon_force_limit_n"]
        peak_n, where = self._reference_peak(targets["support_pct"] / 100.0)
        if peak_n <= limit:
            return None
        return (
            f"the tendon force limit ({limit:.0f} N) is below the {peak_n:.0f} N the "
            f"reference asks for {where}; raise the limit"
            + (" or lower the support" if self.variant == "wearable" else "")
        )

    def _reference_peak(self, support_fraction: float) -> tuple[float, str]:
        """(largest force the selected exercise's reference asks for [N], where).

        On the wearer, F_ga over the elevations the sine spans (offset +- amplitude, every
        0.5 deg); on the testbench, the force profile sampled every 10 ms (its exercises last
        seconds to minutes, while a wearer's sine may run for days).
        """
        reference = self._reference
        if self.variant == "testbench":
            times = np.arange(0.0, float(reference.duration_s), 0.01)
            peak = max((reference.value(float(t)) for t in times), default=0.0)
            return peak, "at the profile's peak"
        low, high = reference.offset - reference.amplitude, reference.offset + reference.amplitude
        angles = np.linspace(low, high, max(2, math.ceil(math.degrees(high - low) / 0.5) + 1))
        arm = self.estimated_arm
        estimator = GaEstimator(arm.mass_kg, arm.extended_com_m, self.geometry, support_fraction)
        forces = [estimator.reference_force(float(theta)) for theta in angles]
        i = int(np.argmax(forces))
        return forces[i], f"at {math.degrees(angles[i]):.0f} deg of elevation"

    def activate(self) -> None:
        self._running = True
        self._person_hold_rad = None
        if self._supporting:
            # A resume: the force loop never stopped, and restarting its integrator would
            # drop the force the arm rests on.
            self._supporting = False
            return
        for controller in self._controllers.values():
            controller.reset()

    def pause(self) -> None:
        """The exercise's clock stops, the wearer holds still where the arm is, and the suit
        keeps supporting it.

        Releasing the tendon would drop the arm onto the wearer's muscles, which were
        carrying only their share of its weight (up to about 27 deg of fall at raised
        postures). Unpowered, or on the testbench (no arm to drop), a pause releases the
        tendon as a stop does.
        """
        supporting = self.variant == "wearable" and self.mode in self._controllers
        if not supporting:
            self.deactivate()
        self._running = False
        self._supporting = supporting
        if self.variant == "wearable":
            self._person_hold_rad = float(self.data.qpos[self._shoulder_qpos])

    def deactivate(self) -> None:
        self._running = False
        self._supporting = False
        self._person_hold_rad = None
        for controller in self._controllers.values():
            controller.reset()

    def set_mode(self, mode: str) -> None:
        super().set_mode(mode)
        if self._supporting:
            # Changed in a pause (the engine deactivates first only while running): the new
            # controller takes over the support from the present force, not from a state
            # left over from an earlier use.
            for controller in self._controllers.values():
                controller.reset()
        # Unpowered means wearing cuffs and sensors without the tendon (paper II-F): the
        # tendon is unhooked, so a limp drive does not drag on the arm. On the testbench the
        # tendon stays tethered.
        was_hooked = self._hooked
        self._hooked = not (self.variant == "wearable" and mode == "unpowered")
        self.model.tendon_stiffness[self._tendon] = self._stiffness if self._hooked else 0.0
        if self._hooked and not was_hooked and self._ready:
            self._hook_just_taut()

    def _hook_just_taut(self) -> None:
        """Hook the tendon at the present posture without tension or slack.

        The spool is turned by the difference (the cable is hooked at its length); the
        encoder reference moves with it so the measured speed does not jump.
        """
        d = self.data
        wind = self._rest_m - float(d.ten_length[self._tendon])
        d.qpos[self._spool_qpos] += wind
        if self._encoder_last is not None:
            self._encoder_last += math.floor(wind * self._counts_per_m)
        mujoco.mj_step1(self.model, d)
        self._tension = self._tension_now()

    # -- the tendon -------------------------------------------------------------------------------
    def _tension_now(self) -> float:
        """Tendon tension from the present kinematics [N]: k s + c ds/dt, never negative.

        Also sets the damping force to apply in the coming step (0 while slack or unhooked).
        """
        d = self.data
        stretch = float(d.ten_length[self._tendon]) - self._rest_m
        if stretch <= 0.0 or not self._hooked:
            self._damping_force = 0.0
            return 0.0
        elastic = self._stiffness * stretch
        viscous = self._damping * float(d.ten_velocity[self._tendon])
        self._damping_force = max(viscous, -elastic)
        return elastic + self._damping_force

    # -- the tick -----------------------------------------------------------------------------------
    def sense(self, t_s: float) -> None:
        d, rng = self.data, self._sensor_rng
        self._force_meas = self._tension + LOAD_CELL_NOISE_N * rng.standard_normal()
        counts = math.floor(d.qpos[self._spool_qpos] * self._counts_per_m)
        if self._encoder_last is None:
            self._encoder_last = counts
        cable_rate = (counts - self._encoder_last) / self._counts_per_m / self.control_dt_s
        self._encoder_last = counts
        self._spool_velocity_meas = self._spool_speed.step(cable_rate / self.plant.spool_radius_m)
        if self.variant == "wearable" and t_s + 1e-9 >= self._imu_next_s:
            noise = IMU_NOISE_RAD * rng.standard_normal()
            self._theta_meas = float(d.qpos[self._shoulder_qpos]) + noise
            rate_noise = GYRO_NOISE_RAD_S * rng.standard_normal()
            self._rate_meas = float(d.qvel[self._shoulder_dof]) + rate_noise
            self._imu_next_s += IMU_PERIOD_S

    def drive_wearer(self, t_s: float) -> None:
        if self._running:
            self._exercise_time += self.control_dt_s
        if self.variant != "wearable":
            return
        d = self.data
        self._theta_ref = self._reference.value(self._exercise_time)
        if self._person_hold_rad is not None:
            # Paused: the person stops where the arm is, rather than going on pushing at the
            # rate the reference had when its clock stopped.
            target, rate, accel = self._person_hold_rad, 0.0, 0.0
        else:
            # The person's plan: the reference as anticipated, a residual lag behind it.
            t_plan = max(0.0, self._exercise_time - self._anticipation_s)
            target, rate, accel = self._reference.kinematics(t_plan)
        gravity = gravity_torque(target, self._arm_mass_kg, self._arm_com_m)
        theta, dtheta = float(d.qpos[self._shoulder_qpos]), float(d.qvel[self._shoulder_dof])
        tau = self.wearer.step((theta,), (dtheta,), (target,), (rate,), (accel,), (gravity,))
        self._tau_b = tau[0]
        d.ctrl[self._act_human] = self._tau_b

    def _reference_force(self) -> tuple[float, float]:
        """(F_ga or the testbench profile [N], moment arm at the measured elevation [m])."""
        if self.variant == "testbench":
            force = self._reference.value(self._exercise_time) if self._running else 0.0
            return force, self._bench_lever_arm_m
        support = self.params["support_pct"] / 100.0
        estimator = self._estimator
        if estimator is None or estimator.support_fraction != support:
            arm = self.estimated_arm
            estimator = GaEstimator(arm.mass_kg, arm.extended_com_m, self.geometry, support)
            self._estimator = estimator
        return estimator.reference(self._theta_meas)

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        acting = running or self._supporting
        # Idle, nothing is asked of the tendon: a reference shown then would read as a force
        # the suit fails to deliver. Running unpowered, F_ga is still what the suit would ask.
        self._force_ref, moment_arm = self._reference_force() if acting else (0.0, 0.0)
        controller = self._controllers.get(self.mode)
        if not acting or controller is None:
            self._request = _IDLE_REQUEST
            return _IDLE_COMMAND
        self._update_gains()
        x = ForceInput(
            reference_n=self._force_ref,
            measured_n=self._force_meas,
            spool_velocity_rad_s=self._spool_velocity_meas,
            elevation_rate_rad_s=self._rate_meas,
            lever_arm_m=moment_arm,
        )
        self._request = controller.step(x, self.control_dt_s)
        return ActuatorCommand((self._request.value,), (self._request.kind,), enabled=True)

    def _update_gains(self) -> None:
        values = _gains_of(self.params.in_force())
        if values == self._gains_in_use:
            return
        df_kp, df_ki, dff_kp, dff_ki, if_kp, if_ki, if_ks = values
        c = self._controllers
        c["DF"].set_gains(ForceGains(df_kp, df_ki))
        c["DFF"].set_gains(ForceGains(dff_kp, dff_ki))
        c["IF"].set_gains(ForceGains(if_kp, if_ki), if_ks)
        self._gains_in_use = values

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        limit = self.params["tendon_force_limit_n"]
        return (SafetyReading("tendon force", self._force_meas, limit, "N"),)

    def actuate(self, command: ActuatorCommand) -> None:
        m, d = self.model, self.data
        self._enabled = command.enabled
        if not command.enabled:
            m.opt.disableactuator = self._disabled_all
            d.ctrl[self._act_current] = 0.0
            d.ctrl[self._act_speed] = 0.0
            d.ctrl[self._act_integral] = 0.0
            d.act[self._current_state] = 0.0
            self._speed_engaged = False
            return
        value = command.values[0]
        if command.kinds[0] == "effort":
            m.opt.disableactuator = 1 << mdl.SPEED_GROUP
            d.ctrl[self._act_current] = value
            self._speed_engaged = False
            return
        m.opt.disableactuator = 1 << mdl.CURRENT_GROUP
        d.act[self._current_state] = 0.0
        d.ctrl[self._act_speed] = value
        d.ctrl[self._act_integral] = value
        # The speed integral is the drive's spool-angle set point; engaging starts it at the
        # spool (no bump), and clamping it within the torque limit's reach is the anti-windup.
        angle = d.actuator_length[self._act_integral]
        if not self._speed_engaged:
            d.act[self._integral_state] = angle
            self._speed_engaged = True
        else:
            band = self._integral_band
            d.act[self._integral_state] = max(
                angle - band, min(angle + band, d.act[self._integral_state])
            )

    def advance(self) -> None:
        m, d = self.model, self.data
        qfrc = d.qfrc_applied
        for _ in range(self._substeps):
            force = self._damping_force
            if force != 0.0 or self._applied_damping != 0.0:
                # Tension pulls the path shorter: generalized force -J^T f.
                np.multiply(d.ten_J[self._tendon], -force, out=qfrc)
                self._applied_damping = force
            mujoco.mj_step2(m, d)
            # Stribeck and capstan friction of the sheath for the next step, from the tension
            # of the step just taken (the constraint is assembled in mj_step1).
            velocity = d.qvel[self._spool_dof]
            speed = abs(velocity) / self.plant.spool_radius_m
            base = self._stiction_base if speed <= self._stiction_speed else self._coulomb_base
            # The capstan law depends on which end is the high-tension one (winding: the drive).
            capstan = self._capstan if velocity >= 0.0 else self._capstan_paying_out
            m.dof_frictionloss[self._spool_dof] = base + self._tension * capstan
            mujoco.mj_step1(m, d)
            self._tension = self._tension_now()

    def applied_efforts(self) -> tuple[float, ...]:
        """Drive force at the cable [N] (0 when disabled)."""
        if not self._enabled:
            return (0.0,)
        return (float(self.data.qfrc_actuator[self._spool_dof]),)

    def signals(self) -> dict[str, float]:
        d, plant = self.data, self.plant
        effort = self.applied_efforts()[0]
        current = (
            effort
            * plant.spool_radius_m
            / (plant.torque_constant_nm_a * plant.gear_ratio * plant.gear_efficiency)
        )
        out = {
            "force_ref_n": self._force_ref,
            "force_meas_n": self._force_meas,
            "force_true_n": self._tension,
            "spool_velocity_rad_s": self._spool_velocity_meas,
            "motor_current_a": current,
            "drive_request": self._request.value,
            "exercise_time_s": self._exercise_time,
            "repetitions": float(self._reference.repetitions(self._exercise_time)),
            # Over once the reference has played to its end (a sweep, a testbench profile);
            # the default sine lasts 10^6 s, which no session reaches.
            "exercise_finished": float(self._exercise_time >= self._reference.duration_s),
        }
        if self.variant == "wearable":
            theta = float(d.qpos[self._shoulder_qpos])
            out["theta_rad"] = theta
            out["theta_meas_rad"] = self._theta_meas
            out["theta_ref_rad"] = self._theta_ref
            out["theta_rate_meas_rad_s"] = self._rate_meas
            out["tau_b_nm"] = self._tau_b
            out["tau_g_nm"] = gravity_torque(theta, self._arm_mass_kg, self._arm_com_m)
            out["tendon_length_m"] = tendon_length(theta, self.geometry)
        return out

    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()
