"""The simulated wearer: a patient profile and a volitional joint-torque model.

The person follows a target trajectory the way a participant follows a reference on a screen
(Myoshirt paper II-F). Like any practised mover they carry an internal model of their limb's
dynamics: the planned trajectory's inverse dynamics (inertia x target acceleration plus the
limb's weight) is issued as a feed-forward torque, ahead of the muscle's activation lag, and a
modest feedback on a delayed sense of the arm corrects what the model gets wrong. A familiarised
participant predicts a periodic reference instead of reacting to it, with a short residual lag.
Further: limited strength, a little motor noise, and an impairment level from 0 (healthy) to 1
(no voluntary torque). The internal model is a few percent off, and an assisting device is
learned, not known: the model adapts from the tracking error, as a participant does during a
familiarisation period. Motor adaptation learns loads as functions of limb state (Shadmehr and
Mussa-Ivaldi 1994), so where a joint carries the limb's weight the person learns a gain on
that weight (which also covers gravity assistance, a load shaped like the weight); a joint
without a weight to scale learns a constant load through an integral. Every joint also learns
a load proportional to its planned velocity: the force field of Shadmehr and Mussa-Ivaldi's
experiment was viscous, and a viscous internal model is what people form in it. It also takes
up what the person's model lacks of their own joints' damping and, in the least-squares sense,
a device's direction-dependent friction.

The law is per joint (``VolitionalTorque``). On a limb with a coupled inertia matrix (a
two-link arm) it runs in computed-torque form (``ComputedTorqueVolition``): with unit inertia
per joint, its output a joint acceleration command, mapped through the limb's inertia matrix.

All numbers are stated estimates from the motor-control literature, chosen once for every device
and every controller (see ``MotorControl``); none is tuned to a result.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Literal

import numpy as np

from sim.anthropometry import SEXES, Person

Side = Literal["right", "left"]
JointValues = Sequence[float] | np.ndarray
"""One value per joint: a plain sequence, or a 1-D array (a slice of the MuJoCo state is one)."""


class PatientError(ValueError):
    """A patient profile field that is missing or out of range."""


PATIENT_RANGES: dict[str, tuple[float, float]] = {
    "height_m": (1.2, 2.2),
    "mass_kg": (30.0, 200.0),
    "impairment": (0.0, 1.0),
    "body_error": (-0.5, 0.5),
    "upper_arm_m": (0.2, 0.45),
    "forearm_m": (0.18, 0.4),
}
"""Valid range of each number field of :class:`PatientProfile` (its units), as it checks them."""


@dataclass(frozen=True)
class PatientProfile:
    """Who wears the device.

    Attributes:
        pseudonym: display name, no personal data.
        sex: "male" or "female" (selects the segment table).
        height_m: stature [m].
        mass_kg: body mass [kg].
        impairment: 0 = healthy voluntary torque, 1 = none (complete motor injury).
        side: the arm the device is worn on.
        body_error: relative difference of the true arm mass and lengths from the
            anthropometric estimate the controllers use (e.g. 0.1 = 10 % heavier), -0.5..0.5.
        upper_arm_m, forearm_m: measured segment lengths [m] where known (RAUPEX operators
            A-D); None takes them from the segment table.
    """

    pseudonym: str = "participant"
    sex: str = "male"
    height_m: float = 1.75
    mass_kg: float = 75.0
    impairment: float = 0.0
    side: Side = "right"
    body_error: float = 0.0
    upper_arm_m: float | None = None
    forearm_m: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.pseudonym, str) or not (1 <= len(self.pseudonym) <= 64):
            raise PatientError("pseudonym must be text of 1..64 characters")
        if self.sex not in SEXES:
            raise PatientError(f"sex must be one of {list(SEXES)}, got {self.sex!r}")
        for name in ("height_m", "mass_kg", "impairment", "body_error"):
            _check_range(name, getattr(self, name), *PATIENT_RANGES[name])
        if self.side not in ("right", "left"):
            raise PatientError(f"side must be 'right' or 'left', got {self.side!r}")
        for name in ("upper_arm_m", "forearm_m"):
            if getattr(self, name) is not None:
                _check_range(name, getattr(self, name), *PATIENT_RANGES[name])

    @property
    def person(self) -> Person:
        return Person(self.height_m, self.mass_kg, self.sex)  # type: ignore[arg-type]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PatientProfile:
        """Profile from a command or file; unknown fields are refused by name."""
        if not isinstance(values, Mapping):
            raise PatientError("patient must be an object")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known - {"id"})
        if unknown:
            raise PatientError(f"unknown patient field(s) {unknown}; valid: {sorted(known)}")
        kwargs = {k: v for k, v in values.items() if k in known}
        for name in ("height_m", "mass_kg", "impairment", "body_error", "upper_arm_m", "forearm_m"):
            if name in kwargs and kwargs[name] is not None:
                value = kwargs[name]
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise PatientError(f"{name} must be a number, got {type(value).__name__}")
                kwargs[name] = float(value)
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _check_range(name: str, value: object, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PatientError(f"{name} must be a finite number, got {value!r}")
    if not (lo <= value <= hi):
        raise PatientError(f"{name} must be within {lo}..{hi}, got {value}")


@dataclass(frozen=True)
class MotorControl:
    """Parameters of the volitional torque model, the same for every device.

    Attributes:
        feedback_delay_s: proprioceptive loop delay of the corrective feedback [s]
            (long-latency responses, 30-50 ms).
        anticipation_error_s: residual lag of the person's plan behind the true target [s]
            (familiarised participants track predictable sinusoids with a few tens of ms of lag).
        natural_frequency_hz: bandwidth the feedback gains are scaled to, given the limb's
            inertia [Hz]. The feed-forward carries the movement, so the feedback only has to
            correct; 1 Hz gives a joint stiffness of I (2 pi)^2, about 20 N m/rad for an
            extended adult arm, the order of the low joint stiffness measured during
            movement (Gomi and Kawato 1996), well inside what the 40 ms loop can stabilise.
        damping_ratio: of the feedback loop [-].
        activation_time_constant_s: first-order muscle activation dynamics [s] (30-40 ms).
        adaptation_time_s: time constant of learning unmodelled loads [s]: k_i is
            k_p / adaptation_time_s, the integral's gain, and the gravity gain learns at that
            torque rate where the limb's weight is at its largest.
        learns_velocity_loads: whether the person learns a viscous load at all (off: the
            velocity gain stays 0).
        velocity_adaptation_time_s: time constant of learning a viscous load [s]: the
            velocity gain learns at the integral's torque rate over this time instead of
            ``adaptation_time_s``. Learning a new force field takes tens of movements
            (Shadmehr and Mussa-Ivaldi 1994), slower than re-weighting one's own arm. Measured
            on a unit test's 1-DOF arm in a 2 N m s/rad field (tests/test_patient.py): the
            field is learned within 1 % from 0.1 to 2 Hz. At 3 Hz the plan's own inertial
            torque (93 N m) exceeds the 50 N m strength and the learning holds (see
            :class:`VolitionalTorque`); with ten times the strength it learns 1.88 there. With
            impairment the loop is slower and the learned load falls short of the field at
            the higher frequencies (impairment 0.8: 96 % at 0.5 Hz, 39 % at 1-2 Hz), yet
            tracking never gets worse than without learning.
        adaptation_speed_floor_rad_s: speed added (in quadrature) to the regressor's root mean
            square [rad/s], the normalised rule's regulariser: it bounds the rate while the plan
            holds still, where a velocity load is neither felt nor learned. 0.1 rad/s
            (6 deg/s) is well below the movements the protocols ask for (eq. 18 at 0.1 Hz:
            0.31 rad/s rms, learning there at 90 % of the normalised rate).
        strength_nm: largest voluntary torque of a healthy joint [N m] (shoulder abductors
            40-60 N m in healthy adults; elbow flexors similar).
        noise_nm: standard deviation of motor noise (white, then activation-filtered) [N m].
        signal_noise_fraction: signal-dependent noise as a fraction of the torque [-].
        internal_model_error: relative error of the person's model of their own limb's
            inertia and weight [-] (positive: overestimated).
    """

    feedback_delay_s: float = 0.04
    anticipation_error_s: float = 0.03
    natural_frequency_hz: float = 1.0
    damping_ratio: float = 0.8
    activation_time_constant_s: float = 0.035
    adaptation_time_s: float = 1.0
    learns_velocity_loads: bool = True
    velocity_adaptation_time_s: float = 5.0
    adaptation_speed_floor_rad_s: float = 0.1
    strength_nm: float = 50.0
    noise_nm: float = 0.15
    signal_noise_fraction: float = 0.02
    internal_model_error: float = 0.05

    def __post_init__(self) -> None:
        for name, (lo, hi) in _MOTOR_CONTROL_RANGES.items():
            _check_range(name, getattr(self, name), lo, hi)
        if not isinstance(self.learns_velocity_loads, bool):
            raise PatientError(
                f"learns_velocity_loads must be true or false, got {self.learns_velocity_loads!r}"
            )


_MOTOR_CONTROL_RANGES: dict[str, tuple[float, float]] = {
    "feedback_delay_s": (0.0, 0.5),
    "anticipation_error_s": (0.0, 0.5),
    "natural_frequency_hz": (0.05, 10.0),
    "damping_ratio": (0.05, 5.0),
    "activation_time_constant_s": (0.001, 0.5),
    "adaptation_time_s": (0.01, 1000.0),
    "velocity_adaptation_time_s": (0.01, 1000.0),
    "adaptation_speed_floor_rad_s": (1e-3, 10.0),
    "strength_nm": (0.0, 500.0),
    "noise_nm": (0.0, 50.0),
    "signal_noise_fraction": (0.0, 1.0),
    "internal_model_error": (-0.5, 0.5),
}


class VolitionalTorque:
    """Voluntary joint torques tau_b of a person tracking a target, for n joints.

    Per joint and tick, with the plan (target, its rate and acceleration, and the limb's weight
    at the target posture) given by the caller:

        tau_ff = (1 + eps) (I * target_accel + gravity) + lam * gravity + b * target_rate
        u_ff   = tau_ff + tau_act * d(tau_ff)/dt            issued ahead of activation
        e      = target(t - d) - theta(t - d)               sensed with delay d
        u      = capacity (u_ff + k_p e + k_d de/dt + a) + noise, clipped to strength
        tau_b  = activation low-pass of u

    and the adaptation, per joint: with a gravity scale G_s, d(lam)/dt = k_i e gravity(t - d)
    / G_s^2 and a = 0; without one, lam = 0 and a = k_i int e dt (a constant load). The
    velocity gain b (a viscous load) learns for every joint by normalised least mean squares
    on a filtered regressor (the filtered-x rule of adaptive feed-forward control),

        d(b)/dt = k_v e x / (<x^2> + v_0^2),    k_v = k_p / velocity_adaptation_time_s,

    where x is the planned rate as the person's own limb would turn it into motion: the
    delayed plan rate passed through a forward model of their feedback loop (unit inertia,
    x'' = c w_n^2 (v - x(t - d)) - 2 c zeta w_n x'(t - d), the law's own bandwidth, damping
    and delay, c the capacity), <x^2> its mean square over ``adaptation_time_s`` and v_0 =
    ``adaptation_speed_floor_rad_s``. Correlating the error with the plan rate itself would
    have the wrong sign above the feedback's bandwidth, where a torque moves the limb in
    antiphase, and the learning would diverge; the forward model aligns the two. While the
    drive is at the strength limit, and for the feedback delay plus the activation time
    after, the gain holds (conditional integration): that error measures the person's
    weakness, not the load.

    Comparing the delayed sense with the equally delayed plan is what the nervous system can
    do (an efference copy of the plan); comparing it with the present plan would read the
    delay itself as an error. The derivative term inverts the first-order activation exactly,
    so the feed-forward arrives on time.

    Args:
        inertia_kgm2: (n,) effective inertia of each joint's limb [kg m^2]; scales the gains
            and is the internal model's inertia.
        impairment: 0..1, scales strength and every voluntary term down to nothing.
        dt_s: control period [s].
        rng: random generator (seeded by the caller).
        params: motor-control parameters.
        gravity_scale_nm: (n,) each limb's largest gravity torque G_s [N m] (limb
            horizontal); None, or 0 for a joint, makes that joint adapt through the integral.
    """

    def __init__(
        self,
        inertia_kgm2: Sequence[float],
        impairment: float,
        dt_s: float,
        rng: np.random.Generator,
        params: MotorControl | None = None,
        gravity_scale_nm: Sequence[float] | None = None,
    ) -> None:
        self.params = params or MotorControl()
        p = self.params
        _check_range("impairment", impairment, 0.0, 1.0)
        _check_range("dt_s", dt_s, 1e-5, 0.1)
        inertia = [float(i) for i in inertia_kgm2]
        if not inertia:
            raise PatientError("inertia_kgm2 must have one entry per joint")
        for value in inertia:
            _check_range("inertia_kgm2", value, 1e-4, 100.0)
        self.n = len(inertia)
        self.inertia = tuple(inertia)
        omega = 2.0 * math.pi * p.natural_frequency_hz
        self.kp = tuple(i * omega**2 for i in inertia)
        self.kd = tuple(i * 2.0 * p.damping_ratio * omega for i in inertia)
        self.ki = tuple(k / p.adaptation_time_s for k in self.kp)
        if gravity_scale_nm is None:
            gravity_scale_nm = (0.0,) * self.n
        scales = [float(g) for g in gravity_scale_nm]
        if len(scales) != self.n:
            raise PatientError(f"gravity_scale_nm must have {self.n} entries, got {len(scales)}")
        for value in scales:
            _check_range("gravity_scale_nm", value, 0.0, 1000.0)
        self._gravity_rate = tuple(
            k / (g * g) if g > 0.0 else 0.0 for k, g in zip(self.ki, scales, strict=True)
        )
        self.capacity = 1.0 - impairment
        self.dt_s = dt_s
        self.rng = rng
        self._alpha = dt_s / (p.activation_time_constant_s + dt_s)
        self._lead = p.activation_time_constant_s / dt_s
        self._model_gain = 1.0 + p.internal_model_error
        self._limit = p.strength_nm * self.capacity
        self._noise_scale = p.noise_nm * math.sqrt(p.activation_time_constant_s / dt_s)
        self._delay = max(1, round(p.feedback_delay_s / dt_s))
        # A drive reaches the sensed error after the activation lag and the feedback delay.
        self._clip_memory = self._delay + round(p.activation_time_constant_s / dt_s)
        zeros = (0.0,) * self.n
        self._ring: list[tuple[tuple[float, ...], ...]] = []
        self._index = 0
        self._integral = list(zeros)
        self._gravity_gain = list(zeros)
        self._viscous = _ViscousFieldLearner(
            self.n, self.kp, p, dt_s, self._delay, 1.0 - impairment
        )
        self._since_clip = [self._clip_memory] * self.n  # ticks since the drive was clipped
        self._ff_last = list(zeros)
        self._torque = list(zeros)
        self.reset(zeros)

    def reset(self, theta: Sequence[float], gravity_nm: Sequence[float] | None = None) -> None:
        """Start at rest at ``theta`` [rad], holding the limb against ``gravity_nm`` [N m].

        With ``gravity_nm`` the person begins already holding the posture (torque and
        feed-forward at the modelled weight); without it, from zero torque.
        """
        theta = tuple(float(x) for x in theta)
        if len(theta) != self.n:
            raise PatientError(f"theta must have {self.n} entries, got {len(theta)}")
        zeros = (0.0,) * self.n
        held = zeros if gravity_nm is None else tuple(float(g) for g in gravity_nm)
        self._ring = [(theta, zeros, theta, zeros, held)] * self._delay
        self._index = 0
        self._integral = list(zeros)
        self._gravity_gain = list(zeros)
        self._viscous.reset()
        self._since_clip = [self._clip_memory] * self.n  # ticks since the drive was clipped
        if len(held) != self.n:
            raise PatientError(f"gravity_nm must have {self.n} entries, got {len(held)}")
        self._ff_last = [self._model_gain * g for g in held]
        self._torque = [self.capacity * f for f in self._ff_last]

    @property
    def gravity_gain(self) -> tuple[float, ...]:
        """Learned correction lam of the gravity model per joint [-] (0 at reset)."""
        return tuple(self._gravity_gain)

    @property
    def velocity_gain(self) -> tuple[float, ...]:
        """Learned viscous load b per joint (0 at reset): torque per planned rate [N m s/rad];
        in :class:`ComputedTorqueVolition`'s acceleration units [1/s]."""
        return tuple(self._viscous.gain)

    @property
    def torque(self) -> tuple[float, ...]:
        """The present voluntary torque per joint [N m] (after the last step or reset)."""
        return tuple(self._torque)

    def step(
        self,
        theta: JointValues,
        dtheta: JointValues,
        target: JointValues,
        dtarget: JointValues,
        ddtarget: JointValues,
        gravity_nm: JointValues,
    ) -> tuple[float, ...]:
        """tau_b for this tick [N m], one per joint.

        Args:
            theta, dtheta: true joint angles [rad] and rates [rad/s] (the body's own sense).
            target, dtarget, ddtarget: the person's plan [rad], [rad/s], [rad/s^2] (the
                reference as anticipated, i.e. with the residual lag already applied).
            gravity_nm: the limb's gravity torque at the planned posture [N m]; the
                person's internal model of it is off by ``internal_model_error``.
        """
        p = self.params
        old_theta, old_dtheta, old_target, old_dtarget, old_gravity = self._ring[self._index]
        self._ring[self._index] = (
            tuple(theta),
            tuple(dtheta),
            tuple(target),
            tuple(dtarget),
            tuple(gravity_nm),
        )
        self._index = (self._index + 1) % self._delay
        if self.capacity <= 0.0:
            self._torque = [0.0] * self.n
            return tuple(self._torque)
        limit, alpha, capacity = self._limit, self._alpha, self.capacity
        out = []
        dt = self.dt_s
        for i in range(self.n):
            error = old_target[i] - old_theta[i]
            rate = self._gravity_rate[i]
            if rate > 0.0:
                # The error sensed now belongs to the posture planned one delay ago.
                gain = self._gravity_gain[i] + rate * error * old_gravity[i] * dt
                self._gravity_gain[i] = max(-2.0, min(2.0, gain))
                integral = 0.0
            else:
                integral = self._integral[i] + self.ki[i] * error * dt
                integral = max(-limit, min(limit, integral))
                self._integral[i] = integral
            held = self._since_clip[i] < self._clip_memory
            viscous = self._viscous.learn(i, error, old_dtarget[i], limit, held)
            gain = self._gravity_gain[i]
            weight = (self._model_gain + gain) * gravity_nm[i]
            feedforward = (
                self._model_gain * self.inertia[i] * ddtarget[i] + weight + viscous * dtarget[i]
            )
            issued = feedforward + self._lead * (feedforward - self._ff_last[i])
            self._ff_last[i] = feedforward
            rate_error = old_dtarget[i] - old_dtheta[i]
            drive = capacity * (issued + self.kp[i] * error + self.kd[i] * rate_error + integral)
            noise_std = self._noise_scale + p.signal_noise_fraction * abs(drive)
            drive += noise_std * self.rng.standard_normal()
            # At full strength the error says nothing about the load: the viscous learning
            # holds (conditional integration) until that drive has passed through the sensed
            # error, instead of winding up.
            self._since_clip[i] = 0 if abs(drive) >= limit else self._since_clip[i] + 1
            drive = max(-limit, min(limit, drive))
            torque = self._torque[i] + alpha * (drive - self._torque[i])
            self._torque[i] = torque
            out.append(torque)
        return tuple(out)


class _ViscousFieldLearner:
    """The velocity gains b of :class:`VolitionalTorque` and their filtered-x regressors.

    Args:
        n: number of joints.
        kp: (n,) the law's feedback stiffness per joint [N m/rad]; k_v = k_p / T_v.
        params: the person's motor-control parameters.
        dt_s: control period [s].
        delay_ticks: the law's feedback delay in ticks (the forward model's delay).
        capacity: 1 - impairment [-]; scales the forward model's feedback as it scales the
            law's.
    """

    def __init__(
        self,
        n: int,
        kp: Sequence[float],
        params: MotorControl,
        dt_s: float,
        delay_ticks: int,
        capacity: float,
    ) -> None:
        self.n = n
        learns = params.learns_velocity_loads
        self.rate = tuple(k / params.velocity_adaptation_time_s if learns else 0.0 for k in kp)
        self.floor_sq = params.adaptation_speed_floor_rad_s**2
        self.floor = params.adaptation_speed_floor_rad_s
        self.average_ticks = max(1, round(params.adaptation_time_s / dt_s))
        omega = 2.0 * math.pi * params.natural_frequency_hz
        # Impairment scales the feedback as well: the loop the forward model describes is
        # capacity x k_p, capacity x k_d.
        self.stiffness = capacity * omega * omega
        self.damping = capacity * 2.0 * params.damping_ratio * omega
        self.dt_s = dt_s
        self.delay_ticks = delay_ticks
        self.reset()

    def reset(self) -> None:
        """Forget the learned field and the forward model's state."""
        zero = (0.0, 0.0)
        self.gain = [0.0] * self.n
        self.mean_square = [0.0] * self.n
        self.ticks = [0] * self.n
        self.state = [zero] * self.n
        self.history = [[zero] * self.delay_ticks for _ in range(self.n)]
        self.slot = 0

    def learn(
        self, joint: int, error: float, planned_rate: float, limit: float, hold: bool = False
    ) -> float:
        """Update joint ``joint``'s gain from the sensed ``error`` [rad] and the equally delayed
        ``planned_rate`` [rad/s]; the gain b now in force [N m s/rad; 1/s in the acceleration
        units of :class:`ComputedTorqueVolition`].

        ``limit`` (the law's strength) bounds the learned load at the floor speed; ``hold``
        advances the forward model without learning (the drive was at its limit). Call once
        per joint per tick, joints in order.
        """
        dt = self.dt_s
        position, rate = self.state[joint]
        history = self.history[joint]
        sensed_position, sensed_rate = history[self.slot]
        accel = self.stiffness * (planned_rate - sensed_position) - self.damping * sensed_rate
        rate += accel * dt
        position += rate * dt
        self.state[joint] = history[self.slot] = (position, rate)
        if joint == self.n - 1:
            self.slot = (self.slot + 1) % self.delay_ticks
        # The running mean starts as a plain mean of what has been seen (not as an average
        # with zeros), so the normalised rate is not inflated while the mean fills.
        ticks = self.ticks[joint] = min(self.ticks[joint] + 1, self.average_ticks)
        mean_square = self.mean_square[joint]
        mean_square += (position * position - mean_square) / ticks
        self.mean_square[joint] = mean_square
        if hold:
            return self.gain[joint]
        step = self.rate[joint] * error * position / (mean_square + self.floor_sq) * dt
        bound = limit / self.floor
        self.gain[joint] = gain = max(-bound, min(bound, self.gain[joint] + step))
        return gain


class ComputedTorqueVolition:
    """Voluntary torques of a multi-joint limb: :class:`VolitionalTorque` in computed-torque form.

    :class:`VolitionalTorque` is a per-joint law, its gains sized on one inertia per joint. On a
    limb whose inertia matrix is strongly coupled (a two-link arm: M12 about twice M22) per-joint
    gains with the feedback delay make the free limb unstable. A practised mover's internal
    model is the limb's full dynamics, so here the law runs with unit inertia per joint, its
    output u is a joint acceleration command [rad/s^2] (feed-forward, delayed feedback,
    adaptation), and the torque is

        tau = M(theta) u, each joint clipped to strength_nm x capacity,

    so every term is M-weighted and each joint's loop has the law's design bandwidth
    (``MotorControl.natural_frequency_hz``) whatever the coupling.

    The law's own strength clip is set to its largest accepted value
    (``ACCELERATION_CEILING_RAD_S2``, never reached): strength is a torque, clipped after the
    inertia map. The motor noise, a torque in ``params``, is referred to the acceleration law
    through ``noise_inertia_kgm2``: a joint of that inertia gets ``params.noise_nm``.

    Args:
        n: number of joints.
        impairment: 0..1, scales strength and every voluntary term down to nothing.
        dt_s: control period [s].
        rng: random generator (seeded by the caller).
        params: the person's motor-control parameters (torque units, as for the per-joint law).
        noise_inertia_kgm2: inertia the torque noise is referred to [kg m^2] (e.g. the distal
            joint's, whose inertia changes least with posture).
        gravity_scale_rad_s2: (n,) each joint's largest gravity acceleration [rad/s^2] (its
            largest gravity torque over its inertia), the law's gravity-adaptation normaliser;
            None, or 0 for a joint, makes that joint adapt through the integral.

    Attributes:
        law: the unit-inertia :class:`VolitionalTorque` (acceleration units).
        params: the person's parameters as given (torque units).
        capacity: 1 - impairment [-].
        strength_nm: largest voluntary torque per joint [N m]: ``params.strength_nm`` x capacity.
    """

    ACCELERATION_CEILING_RAD_S2: ClassVar[float] = _MOTOR_CONTROL_RANGES["strength_nm"][1]
    """The law's strength in acceleration units [rad/s^2]: the largest it accepts."""

    def __init__(
        self,
        n: int,
        impairment: float,
        dt_s: float,
        rng: np.random.Generator,
        params: MotorControl | None = None,
        *,
        noise_inertia_kgm2: float,
        gravity_scale_rad_s2: Sequence[float] | None = None,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise PatientError(f"n must be a positive number of joints, got {n!r}")
        self.params = params or MotorControl()
        _check_range("noise_inertia_kgm2", noise_inertia_kgm2, 1e-4, 100.0)
        if gravity_scale_rad_s2 is not None:
            # Checked here so that an error names this argument, not the law's.
            if len(gravity_scale_rad_s2) != n:
                raise PatientError(
                    f"gravity_scale_rad_s2 must have {n} entries, got {len(gravity_scale_rad_s2)}"
                )
            for value in gravity_scale_rad_s2:
                _check_range("gravity_scale_rad_s2", value, 0.0, 1000.0)
        law_params = replace(
            self.params,
            strength_nm=self.ACCELERATION_CEILING_RAD_S2,
            noise_nm=self.params.noise_nm / noise_inertia_kgm2,
        )
        self.law = VolitionalTorque(
            (1.0,) * n,
            impairment,
            dt_s,
            rng,
            law_params,
            gravity_scale_nm=gravity_scale_rad_s2,
        )
        self.n = self.law.n
        self.capacity = self.law.capacity
        self.strength_nm = self.params.strength_nm * (1.0 - impairment)
        self._acceleration: tuple[float, ...] = (0.0,) * self.n

    def reset(self, theta: Sequence[float], gravity_rad_s2: Sequence[float] | None = None) -> None:
        """Start at rest at ``theta`` [rad], holding the limb against ``gravity_rad_s2``.

        ``gravity_rad_s2`` is the limb's weight in acceleration units, M^-1 G [rad/s^2]; None
        starts from zero torque (as :meth:`VolitionalTorque.reset`).
        """
        self.law.reset(theta, gravity_rad_s2)
        self._acceleration = (0.0,) * self.n

    @property
    def acceleration(self) -> tuple[float, ...]:
        """The last acceleration command u [rad/s^2] (zeros after reset)."""
        return self._acceleration

    def acceleration_command(
        self,
        theta: Sequence[float],
        dtheta: Sequence[float],
        target: Sequence[float],
        dtarget: Sequence[float],
        ddtarget: Sequence[float],
        gravity_rad_s2: Sequence[float] | None = None,
    ) -> tuple[float, ...]:
        """Advance the law one tick; its acceleration command u [rad/s^2], one per joint.

        For a caller that maps u itself (see :meth:`step` for the arguments); ``gravity_rad_s2``
        is the limb's weight in acceleration units, M^-1 G [rad/s^2] (None: no weight torque).
        """
        gravity = (0.0,) * self.n if gravity_rad_s2 is None else gravity_rad_s2
        self._acceleration = self.law.step(theta, dtheta, target, dtarget, ddtarget, gravity)
        return self._acceleration

    def clip(self, torque_nm: Sequence[float]) -> tuple[float, ...]:
        """``torque_nm`` [N m] with each joint clipped to +-``strength_nm``."""
        limit = self.strength_nm
        return tuple(max(-limit, min(limit, t)) for t in torque_nm)

    def torque(
        self, mass_matrix: Sequence[Sequence[float]], acceleration: Sequence[float]
    ) -> tuple[float, ...]:
        """M u [N m], clipped to strength, for an (n, n) inertia matrix [kg m^2]."""
        out = []
        for row in mass_matrix:
            # Summed left to right in plain floats: the same rounding as a hand-written M u.
            tau = row[0] * acceleration[0]
            for m_ij, u_j in zip(row[1:], acceleration[1:], strict=True):
                tau += m_ij * u_j
            out.append(tau)
        if len(out) != self.n:
            raise PatientError(f"mass_matrix must have {self.n} rows, got {len(out)}")
        return self.clip(out)

    def step(
        self,
        mass_matrix: Sequence[Sequence[float]],
        theta: Sequence[float],
        dtheta: Sequence[float],
        target: Sequence[float],
        dtarget: Sequence[float],
        ddtarget: Sequence[float],
        gravity_rad_s2: Sequence[float] | None = None,
    ) -> tuple[float, ...]:
        """The voluntary joint torques for this tick [N m]: M(theta) u, clipped to strength.

        Args:
            mass_matrix: (n, n) the limb's inertia matrix at ``theta`` [kg m^2].
            theta, dtheta: true joint angles [rad] and rates [rad/s].
            target, dtarget, ddtarget: the person's plan [rad], [rad/s], [rad/s^2].
            gravity_rad_s2: the limb's weight at the planned posture in acceleration units,
                M^-1 G [rad/s^2]; None issues no weight torque (a device carries the weight).
        """
        u = self.acceleration_command(theta, dtheta, target, dtarget, ddtarget, gravity_rad_s2)
        return self.torque(mass_matrix, u)
