"""RAUPEX patient-oriented control: mode selection, bumpless switching (Tran & Tran, sec. 3.3).

Two modes:

* active: the exercise state machine (:mod:`sim.control.raupex_exercises`) produces a ramped set
  point that a joint PD law with gravity and friction feed-forward tracks (for complete motor
  injury: the robot moves the arm);
* passive: the variable impedance controller (:mod:`sim.control.raupex_impedance`) follows the
  operator (for incomplete injury: the operator leads).

Both modes carry the arm with the combined gravity compensation (eq. 4), so the cuff forces are
first reduced to quasi-interaction forces (the modelled load of a relaxed arm moving with the
robot removed, see :func:`~sim.control.raupex_dynamics.quasi_interaction_force`; the robot's
acceleration for it is a filtered derivative of its measured rate, cut-off 10 Hz); otherwise the
weight and inertia of a relaxed patient's arm (tens of N at the cuffs) would read as effort and
select passive mode.

Selection ("the average value of the distributed forces is compared to a pre-defined threshold"):
per cuff, the 2-D quasi force is averaged (signed) over a sliding window of 1 s; the signal is the
magnitude of that mean, averaged over the two cuffs. Signed, because the load of carrying an arm
reverses between accelerating and braking and the arm's ringing on the soft cuffs alternates, so
both cancel in the mean, whereas a patient's own effort along a movement does not (with a relaxed
simulated arm the signed mean is 3-5 times smaller than the mean of |f|, with voluntary movement
nearly the same). 1 s is one period of the 1 Hz maximum operating frequency (Table 2), so the window
holds a complete accelerate-brake pair of a move, and it is short against an exercise (tens of
seconds). Chattering is prevented three ways: hysteresis (enter passive above 3 N, return to active
below 1 N by default, set from the paper's force levels: +-0.45 N in active mode outside
transitions, up to 4.75 N in passive mode); an exit delay: the force must stay below the exit
threshold for 2 s before passive mode is left, because a patient moving on their own is followed
closely in passive mode and the signed mean passes through zero at every reversal of the movement;
and a minimum dwell of 2 s after an automatic switch before the next. The dwell counts from a
switch, not from the start: at the start nothing has switched yet, and a patient who pushes from the
first second would otherwise fight the state machine until the dwell ran out (measured, a healthy
wearer moving on their own from the start: the mean passed 3 N after 0.06-1.2 s, the switch waited
until 2 s, with cuff forces up to 41 N and 9 deg of robot-wearer error meanwhile, one degree short
of the interrupt). No decision is taken before the window holds its first full second: a mean over
fewer samples is not the selection signal. The threshold is the therapist's ("pre-defined"): the
fastest full-range exercises load the cuffs more with a relaxed arm's own inertia (the signal's peak
over one repetition in simulation: 1.7-2.9 N for Ex_11..Ex_43, 3.1, 4.0 and 4.5 N for Ex_51..Ex_53),
so for them the mode is best fixed or the threshold raised: switched into passive mode, a relaxed
arm is lowered past its hanging posture, or, switched while rising, can coast on upwards (nothing
brakes robot and arm but the stops; raupex_impedance.py; the console says so). The therapist can
fix the mode ("active" | "passive") or leave it "automatic".

Bumpless switching: the torque is blended, tau = (1 - s(w)) tau_active + s(w) tau_passive, with w
moving towards 1 (passive) or 0 (active) at 1 / blend_time (default 0.5 s) and s the smoothstep
3w^2 - 2w^3, so the command and its slope are continuous; a reversal mid-blend simply turns w
round. A controller that starts contributing is first initialised from the measurement: the state
machine's ramp restarts at the measured angles (tracking error zero, progress kept), the impedance
controller's derivative filters start at zero.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.control.raupex_dynamics import (
    ChainParams,
    CuffGeometry,
    FrictionParams,
    friction_torque_pair,
    gravity_torque_pair,
    quasi_interaction_force,
)
from sim.control.raupex_exercises import Exercise, ExerciseSetpoint, ExerciseStateMachine
from sim.control.raupex_impedance import (
    FilteredDerivative,
    ImpedanceController,
    ImpedanceOutput,
    ImpedanceParams,
    ParamError,
    ParamSpec,
    RangeWalls,
    RaupexMeasurement,
    validate_against,
)

FloatArray = NDArray[np.float64]

Mode = Literal["active", "passive"]
ModeSetting = Literal["active", "passive", "automatic"]
MODES: tuple[Mode, ...] = get_args(Mode)
MODE_SETTINGS: tuple[ModeSetting, ...] = get_args(ModeSetting)


class ModeError(ValueError):
    """An invalid mode, mode setting or mode-selection parameter."""


MODE_SELECTOR_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "window_s",
        float,
        1.0,
        0.05,
        5.0,
        "s",
        "length of the sliding (signed) mean of the cuff forces",
    ),
    ParamSpec(
        "enter_passive_force_n",
        float,
        3.0,
        0.1,
        50.0,
        "N",
        "windowed mean force above which automatic selection switches to passive mode",
    ),
    ParamSpec(
        "exit_passive_force_n",
        float,
        1.0,
        0.0,
        50.0,
        "N",
        "windowed mean force below which automatic selection returns to active mode (< enter)",
    ),
    ParamSpec(
        "exit_delay_s",
        float,
        2.0,
        0.0,
        30.0,
        "s",
        "time the mean force must stay below the exit threshold before passive mode is left",
    ),
    ParamSpec(
        "min_dwell_s",
        float,
        2.0,
        0.0,
        30.0,
        "s",
        "minimum time after an automatic switch before the next",
    ),
)


@dataclass(frozen=True)
class ModeSelectorParams:
    """Thresholds of the automatic selection; ranges in :data:`MODE_SELECTOR_SPECS`."""

    window_s: float = 1.0
    enter_passive_force_n: float = 3.0
    exit_passive_force_n: float = 1.0
    exit_delay_s: float = 2.0
    min_dwell_s: float = 2.0

    def __post_init__(self) -> None:
        validate_against(self, MODE_SELECTOR_SPECS)
        if not self.exit_passive_force_n < self.enter_passive_force_n:
            raise ModeError(
                "exit_passive_force_n must be below enter_passive_force_n (hysteresis), got "
                f"{self.exit_passive_force_n} >= {self.enter_passive_force_n}"
            )


def _check_setting(setting: str) -> ModeSetting:
    if setting not in MODE_SETTINGS:
        raise ModeError(f"mode setting must be one of {MODE_SETTINGS}, got {setting!r}")
    return setting


def cuff_force_signal(mean_cuff_force_n: ArrayLike) -> float:
    """Selection signal from the windowed mean cuff forces [N], shape (2, 2) -> [N].

    The mean over the two cuffs of the magnitude of each cuff's mean 2-D force.
    """
    f = np.asarray(mean_cuff_force_n, dtype=np.float64)
    if f.shape != (2, 2):
        raise ModeError(f"cuff forces must have shape (2, 2), got {f.shape}")
    return 0.5 * (math.hypot(f[0, 0], f[0, 1]) + math.hypot(f[1, 0], f[1, 1]))


class ModeSelector:
    """Patient-oriented selection block of Fig. 5 (see module docstring)."""

    def __init__(
        self,
        params: ModeSelectorParams | None = None,
        setting: ModeSetting = "automatic",
        initial_mode: Mode = "active",
    ) -> None:
        self._params = params if params is not None else ModeSelectorParams()
        self._setting = _check_setting(setting)
        if initial_mode not in MODES:
            raise ModeError(f"initial_mode must be one of {MODES}, got {initial_mode!r}")
        self._initial: Mode = initial_mode
        # Window samples (dt, f00, f01, f10, f11) and their running sums as Python floats:
        # numpy's per-call cost on a (2, 2) array exceeds the arithmetic at 1 kHz.
        self._samples: deque[tuple[float, float, float, float, float]] = deque()
        self._sum_t = 0.0
        self._sum_ft = [0.0, 0.0, 0.0, 0.0]
        self._mode: Mode = initial_mode
        self._time_in_mode_s = 0.0
        self._since_switch_s = math.inf
        self._quiet_s = 0.0
        self.reset()

    @property
    def params(self) -> ModeSelectorParams:
        return self._params

    def set_params(self, params: ModeSelectorParams) -> None:
        """New thresholds; they apply from the next tick (they gate, not scale, the torque)."""
        self._params = params

    @property
    def setting(self) -> ModeSetting:
        return self._setting

    def set_setting(self, setting: ModeSetting) -> None:
        """Therapist choice: "active", "passive" (fixed) or "automatic"."""
        self._setting = _check_setting(setting)

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def mean_cuff_force_n(self) -> FloatArray:
        """Windowed signed mean of the cuff forces [N], shape (2, 2) (zeros before a sample)."""
        if self._sum_t <= 0.0:
            return np.zeros((2, 2))
        return np.array(self._sum_ft).reshape(2, 2) / self._sum_t

    @property
    def mean_force_n(self) -> float:
        """The selection signal [N]: :func:`cuff_force_signal` of :attr:`mean_cuff_force_n`."""
        if self._sum_t <= 0.0:
            return 0.0
        a = self._sum_ft
        return 0.5 * (math.hypot(a[0], a[1]) + math.hypot(a[2], a[3])) / self._sum_t

    @property
    def time_in_mode_s(self) -> float:
        return self._time_in_mode_s

    def reset(self, mode: Mode | None = None) -> None:
        """Empty the window; start in ``mode`` (default: the initial mode or the fixed setting)."""
        if mode is not None and mode not in MODES:
            raise ModeError(f"mode must be one of {MODES}, got {mode!r}")
        self._samples.clear()
        self._sum_t = 0.0
        self._sum_ft = [0.0, 0.0, 0.0, 0.0]
        if mode is None:
            mode = self._initial if self._setting == "automatic" else self._setting
        self._mode = mode
        self._time_in_mode_s = 0.0
        self._since_switch_s = math.inf  # no automatic switch yet: nothing to chatter against
        self._quiet_s = 0.0

    def _push(self, force: list[float], dt_s: float) -> None:
        f00, f01, f10, f11 = force
        self._samples.append((dt_s, f00, f01, f10, f11))
        self._sum_t += dt_s
        acc = self._sum_ft
        acc[0] += dt_s * f00
        acc[1] += dt_s * f01
        acc[2] += dt_s * f10
        acc[3] += dt_s * f11
        # Keep the newest samples covering at least the window.
        window = self._params.window_s
        while self._samples and self._sum_t - self._samples[0][0] >= window:
            old_dt, o00, o01, o10, o11 = self._samples.popleft()
            self._sum_t -= old_dt
            acc[0] -= old_dt * o00
            acc[1] -= old_dt * o01
            acc[2] -= old_dt * o10
            acc[3] -= old_dt * o11

    def step(self, cuff_force_n: ArrayLike, dt_s: float) -> Mode:
        """Add one tick of (quasi-interaction) cuff forces [N], shape (2, 2); return the mode."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ModeError(f"dt_s must be finite and > 0, got {dt_s}")
        f = np.asarray(cuff_force_n, dtype=np.float64)
        values = f.ravel().tolist()
        if f.shape != (2, 2) or not math.isfinite(sum(values)):
            raise ModeError(f"cuff_force_n must be finite with shape (2, 2), got {f!r}")
        self._push(values, dt_s)
        self._time_in_mode_s += dt_s
        self._since_switch_s += dt_s
        mean = self.mean_force_n
        self._quiet_s = self._quiet_s + dt_s if mean < self._params.exit_passive_force_n else 0.0
        if self._setting != "automatic":
            wanted: Mode = self._setting
        elif self._sum_t < self._params.window_s * (1.0 - 1e-9):
            wanted = self._mode  # the window's mean is not yet the selection signal
        elif self._since_switch_s < self._params.min_dwell_s:
            wanted = self._mode
        elif self._mode == "active" and mean > self._params.enter_passive_force_n:
            wanted = "passive"
        elif (
            self._mode == "passive"
            and mean < self._params.exit_passive_force_n
            and self._quiet_s >= self._params.exit_delay_s
        ):
            wanted = "active"
        else:
            wanted = self._mode
        if wanted != self._mode:
            if self._setting == "automatic":
                self._since_switch_s = 0.0
            self._mode = wanted
            self._time_in_mode_s = 0.0
        return self._mode


@dataclass(frozen=True)
class TrackingGains:
    """Joint PD gains of the active mode's set-point tracking.

    Defaults (300, 150) N m/rad and (20, 8) N m s/rad are an estimate from pole placement on the
    chain inertia with a wearer (0.5..0.9 kg m^2 at the shoulder depending on the elbow angle,
    about 0.2 kg m^2 at the elbow, reflected rotor inertia included): natural frequencies of
    18..28 rad/s (3-4.5 Hz, above the 1 Hz operating range of Table 2), damping ratios 0.6..0.8,
    and a 10 deg error (the safety interrupt, sec. 3.2) demands 52 / 26 N m, about the joint
    limits 44.8 / 32.5 N m.

    Attributes:
        kp_nm_rad: (shoulder, elbow) [N m/rad], > 0.
        kd_nms_rad: (shoulder, elbow) [N m s/rad], >= 0.
    """

    kp_nm_rad: tuple[float, float] = (300.0, 150.0)
    kd_nms_rad: tuple[float, float] = (20.0, 8.0)

    def __post_init__(self) -> None:
        for name, lo_strict in (("kp_nm_rad", True), ("kd_nms_rad", False)):
            vals = getattr(self, name)
            if len(vals) != 2:
                raise ParamError(f"{name} must have 2 entries, got {len(vals)}")
            for k, v in enumerate(vals):
                ok = math.isfinite(v) and (v > 0.0 if lo_strict else v >= 0.0)
                if not ok:
                    raise ParamError(
                        f"{name}[{k}] must be {'> 0' if lo_strict else '>= 0'}, got {v}"
                    )


def tracking_torque(
    setpoint: ExerciseSetpoint,
    meas: RaupexMeasurement,
    gains: TrackingGains,
    chain: ChainParams,
    friction: FrictionParams,
) -> FloatArray:
    """Active-mode joint torque [N m], shape (2,).

    tau = K_p (theta* - theta_R) + K_d (dtheta* - dtheta_R) + G(theta_R) + tau_F(dtheta*):
    gravity (eq. 4) on the measured posture, friction (eq. 5) on the set-point rate so the
    Coulomb feed-forward does not chatter with velocity noise while the arm is held.
    """
    # Scalars per joint (numpy's per-call cost exceeds the arithmetic on 2-vectors).
    s0, s1 = setpoint.theta_rad.tolist()
    sv0, sv1 = setpoint.dtheta_rad_s.tolist()
    t0, t1 = meas.theta_robot_rad.tolist()
    v0, v1 = meas.dtheta_robot_rad_s.tolist()
    (kp0, kp1), (kd0, kd1) = gains.kp_nm_rad, gains.kd_nms_rad
    g0, g1 = gravity_torque_pair(t0, t1, chain)
    f0, f1 = friction_torque_pair(sv0, sv1, friction)
    return np.array(
        [
            kp0 * (s0 - t0) + kd0 * (sv0 - v0) + g0 + f0,
            kp1 * (s1 - t1) + kd1 * (sv1 - v1) + g1 + f1,
        ]
    )


def smoothstep(w: float) -> float:
    """3 w^2 - 2 w^3 on [0, 1]: zero slope at both ends."""
    w = min(max(w, 0.0), 1.0)
    return w * w * (3.0 - 2.0 * w)


@dataclass(frozen=True)
class RaupexCommand:
    """Output of :meth:`PatientOrientedController.step`.

    Attributes:
        torque_nm: joint torque command (shoulder, elbow) [N m], shape (2,), before the safety
            supervisor.
        mode: the mode selected this tick.
        passive_weight: s(w) in [0, 1]: 0 = pure active torque, 1 = pure passive torque.
        mean_force_n: the selection signal [N].
        quasi_force_n: cuff forces without the relaxed arm's load [N], shape (2, 2).
        setpoint: the state machine's output if the active controller ran this tick (the set
            point the robot tracks), else None.
        impedance: the impedance controller's output if it ran this tick, else None.
        guide: the state machine's output whenever it ran this tick: the tracked set point in
            active mode and, with ``guide_in_passive``, the exercise's own progress in passive
            mode, where the patient leads and the robot follows them (the set point the display
            shows and the transitions the patient's movement triggers). None if it did not run.
    """

    torque_nm: FloatArray
    mode: Mode
    passive_weight: float
    mean_force_n: float
    quasi_force_n: FloatArray
    setpoint: ExerciseSetpoint | None
    impedance: ImpedanceOutput | None
    guide: ExerciseSetpoint | None = None


class PatientOrientedController:
    """Patient-oriented control (POC) of Fig. 5: selection, active FSM, passive impedance, blending.

    Args:
        chain: combined operator + robot chain (gravity compensation in both modes).
        friction: friction model (compensation in both modes).
        cuff: cuff geometry on the robot links.
        exercise: the exercise the active mode runs.
        robot_chain: the robot alone; with it the TIFS readings are reduced to quasi-interaction
            forces (chain minus robot_chain is the wearer's arm). None: the readings are taken
            as quasi-interaction forces already.
        impedance_params: initial passive-mode parameters.
        tracking: active-mode PD gains.
        selector_params: automatic-selection thresholds.
        setting: "active" | "passive" | "automatic".
        blend_time_s: duration of a full mode blend [s], 0..2 (0 switches hard).
        acceleration_cutoff_hz: cut-off of the robot acceleration estimate used for the
            quasi-interaction forces [Hz], > 0.
        impedance_ramp_time_constant_s: time constant of the impedance parameters' own ramp
            [s], >= 0; 0 when the caller ramps them already (see
            :class:`~sim.control.raupex_impedance.ImpedanceController`).
        guide_in_passive: keep the exercise's state machine running in passive mode as the
            patient's guide (sec. 3.3: the passive mode supplies "as much effort as a patient
            needs to perform exercises"): its set point ramps on at the exercise's speed and
            its transitions follow the measured posture, which the patient's own movement
            leads; the robot does not track it. Off: the exercise waits in passive mode.
        range_walls: the passive mode's virtual walls at the edge of the exercise range
            (:class:`~sim.control.raupex_impedance.RangeWalls`), None for none.
    """

    def __init__(
        self,
        chain: ChainParams,
        friction: FrictionParams,
        cuff: CuffGeometry,
        exercise: Exercise,
        robot_chain: ChainParams | None = None,
        impedance_params: ImpedanceParams | None = None,
        tracking: TrackingGains | None = None,
        selector_params: ModeSelectorParams | None = None,
        setting: ModeSetting = "automatic",
        blend_time_s: float = 0.5,
        acceleration_cutoff_hz: float = 10.0,
        impedance_ramp_time_constant_s: float = 0.25,
        guide_in_passive: bool = False,
        range_walls: RangeWalls | None = None,
    ) -> None:
        if not (math.isfinite(blend_time_s) and 0.0 <= blend_time_s <= 2.0):
            raise ModeError(f"blend_time_s must be within 0..2 s, got {blend_time_s}")
        self._chain = chain
        self._robot_chain = robot_chain
        self._cuff = cuff
        self._friction = friction
        self._tracking = tracking if tracking is not None else TrackingGains()
        self._blend_time_s = blend_time_s
        self._selector = ModeSelector(selector_params, setting=setting)
        self._fsm = ExerciseStateMachine(exercise)
        self._impedance = ImpedanceController(
            chain,
            friction,
            cuff,
            impedance_params,
            impedance_ramp_time_constant_s,
            walls=range_walls,
        )
        self._accel = FilteredDerivative(acceleration_cutoff_hz)
        self._w = 0.0
        self._active_running = False
        self._passive_running = False
        self._guide_running = False
        self.guide_in_passive = guide_in_passive
        self.reset()

    @property
    def selector(self) -> ModeSelector:
        return self._selector

    @property
    def state_machine(self) -> ExerciseStateMachine:
        return self._fsm

    @property
    def impedance(self) -> ImpedanceController:
        return self._impedance

    @property
    def passive_weight(self) -> float:
        return smoothstep(self._w)

    def set_mode_setting(self, setting: ModeSetting) -> None:
        """Therapist mode choice; the switch itself is blended."""
        self._selector.set_setting(setting)

    def set_impedance_params(self, params: ImpedanceParams) -> None:
        """New passive-mode parameters (ramped, see :class:`ImpedanceController`)."""
        self._impedance.set_params(params)

    def set_exercise(self, exercise: Exercise) -> None:
        """Run ``exercise`` from its first state; the ramp restarts at the next measured posture."""
        self._fsm = ExerciseStateMachine(exercise)
        self._active_running = False
        self._guide_running = False

    def reset(self) -> None:
        """Back to the selector's start mode with no controller history."""
        self._selector.reset()
        self._w = 1.0 if self._selector.mode == "passive" else 0.0
        self._fsm.reset()
        self._impedance.reset()
        self._accel.reset()
        self._active_running = False
        self._passive_running = False
        self._guide_running = False

    def step(self, meas_raw: RaupexMeasurement, dt_s: float) -> RaupexCommand:
        """One control tick of length ``dt_s`` [s] on the raw TIFS readings."""
        if self._robot_chain is None:
            meas = meas_raw
        else:
            quasi = quasi_interaction_force(
                meas_raw.cuff_force_n,
                meas_raw.theta_robot_rad,
                self._chain,
                self._robot_chain,
                self._cuff,
                meas_raw.dtheta_robot_rad_s,
                self._accel.step(meas_raw.dtheta_robot_rad_s, dt_s),
            )
            meas = meas_raw.with_cuff_force(quasi)
        mode = self._selector.step(meas.cuff_force_n, dt_s)
        target = 1.0 if mode == "passive" else 0.0
        if self._blend_time_s == 0.0:
            self._w = target
        else:
            rate = dt_s / self._blend_time_s
            self._w = (
                min(self._w + rate, target) if target > self._w else max(self._w - rate, target)
            )
        s = smoothstep(self._w)

        setpoint: ExerciseSetpoint | None = None
        tau_active: FloatArray | None = None
        if s < 1.0:
            if not self._active_running:
                self._fsm.resync(meas.theta_robot_rad, meas.dtheta_robot_rad_s)
                self._active_running = True
            setpoint = self._fsm.step(meas.theta_robot_rad, dt_s)
            tau_active = tracking_torque(
                setpoint, meas, self._tracking, self._chain, self._friction
            )
        else:
            # Active mode resynchronises the ramp to the measured posture when it takes over
            # again, keeping the exercise's progress.
            self._active_running = False
        guide = setpoint
        if guide is None and self.guide_in_passive:
            if not self._guide_running:
                # As for active mode: the guide resumes where the arm is (after a start, a
                # reset, a new exercise), keeping the exercise's progress.
                self._fsm.resync(meas.theta_robot_rad, meas.dtheta_robot_rad_s)
            guide = self._fsm.step(meas.theta_robot_rad, dt_s)
        # Stepped this tick, as guide or tracked set point: the ramp is continuous next tick.
        self._guide_running = guide is not None

        imp: ImpedanceOutput | None = None
        tau_passive: FloatArray | None = None
        if s > 0.0:
            if not self._passive_running:
                self._impedance.start(meas)
                self._passive_running = True
            imp = self._impedance.step(meas, dt_s)
            tau_passive = imp.torque_nm
        else:
            self._passive_running = False

        if tau_passive is None:
            torque = tau_active
        elif tau_active is None:
            torque = tau_passive.copy()
        else:
            torque = (1.0 - s) * tau_active + s * tau_passive
        return RaupexCommand(
            torque_nm=torque,  # type: ignore[arg-type]
            mode=mode,
            passive_weight=s,
            mean_force_n=self._selector.mean_force_n,
            quasi_force_n=meas.cuff_force_n,
            setpoint=setpoint,
            impedance=imp,
            guide=guide,
        )
