"""The simulated wearer: a patient profile and a volitional joint-torque model.

The person follows a target trajectory the way a participant follows a reference on a screen
(Myoshirt paper II-F): feedback on a delayed sense of their own arm, a short anticipation of the
target (a familiarised participant predicts a periodic reference instead of reacting to it),
limited bandwidth (muscle activation), limited strength, a little motor noise, and an impairment
level from 0 (healthy) to 1 (no voluntary torque). The person's internal model of their own arm's
weight is imperfect; an integral term plays the slow adaptation a participant shows after the
familiarisation period, so an assisting device is learned, not known.

All numbers are stated estimates from the motor-control literature, chosen once for every device
and every controller (see ``MotorControl``); none is tuned to a result.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np

from sim.anthropometry import SEXES, Person

Side = Literal["right", "left"]


class PatientError(ValueError):
    """A patient profile field that is missing or out of range."""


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
        _check_range("height_m", self.height_m, 1.2, 2.2)
        _check_range("mass_kg", self.mass_kg, 30.0, 200.0)
        _check_range("impairment", self.impairment, 0.0, 1.0)
        _check_range("body_error", self.body_error, -0.5, 0.5)
        if self.side not in ("right", "left"):
            raise PatientError(f"side must be 'right' or 'left', got {self.side!r}")
        if self.upper_arm_m is not None:
            _check_range("upper_arm_m", self.upper_arm_m, 0.2, 0.45)
        if self.forearm_m is not None:
            _check_range("forearm_m", self.forearm_m, 0.18, 0.4)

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
        feedback_delay_s: proprioceptive/visual loop delay of the corrective feedback [s]
            (long-latency responses, 30-50 ms; visual corrections are slower, but a tracked
            periodic target is anticipated, see ``anticipation_error_s``).
        anticipation_error_s: residual lag of the predicted target behind the true one [s]
            (familiarised participants track sinusoids with a few tens of ms of lag).
        natural_frequency_hz: closed-loop bandwidth the feedback gains are scaled to, given
            the limb's inertia [Hz] (voluntary arm tracking is limited to about 1-2 Hz).
        damping_ratio: of the feedback loop [-].
        activation_time_constant_s: first-order muscle activation dynamics [s] (30-40 ms).
        adaptation_time_s: time constant of the integral term learning unmodelled loads [s].
        strength_nm: largest voluntary torque of a healthy joint [N m] (shoulder abductors
            40-60 N m in healthy adults; elbow flexors similar).
        noise_nm: standard deviation of motor noise (white, then activation-filtered) [N m].
        signal_noise_fraction: signal-dependent noise as a fraction of the torque [-].
        internal_model_error: relative error of the person's own gravity model [-].
    """

    feedback_delay_s: float = 0.04
    anticipation_error_s: float = 0.03
    natural_frequency_hz: float = 1.6
    damping_ratio: float = 0.8
    activation_time_constant_s: float = 0.035
    adaptation_time_s: float = 1.0
    strength_nm: float = 50.0
    noise_nm: float = 0.15
    signal_noise_fraction: float = 0.02
    internal_model_error: float = 0.05


@dataclass
class _History:
    """Ring buffer of (theta, dtheta) so feedback can use delayed state."""

    size: int
    n: int
    theta: np.ndarray = field(init=False)
    dtheta: np.ndarray = field(init=False)
    index: int = 0

    def __post_init__(self) -> None:
        self.theta = np.zeros((self.size, self.n))
        self.dtheta = np.zeros((self.size, self.n))

    def fill(self, theta: np.ndarray) -> None:
        self.theta[:] = theta
        self.dtheta[:] = 0.0

    def push(self, theta: np.ndarray, dtheta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Store the present state; return the oldest (delayed) one."""
        self.index = (self.index + 1) % self.size
        old_theta = self.theta[self.index].copy()
        old_dtheta = self.dtheta[self.index].copy()
        self.theta[self.index] = theta
        self.dtheta[self.index] = dtheta
        return old_theta, old_dtheta


class VolitionalTorque:
    """Voluntary joint torques tau_b of a person tracking a target, for n joints.

    Args:
        inertia_kgm2: (n,) effective inertia of each joint's limb [kg m^2], scales the gains.
        impairment: 0..1, scales strength and feedback down to nothing.
        dt_s: control period [s].
        rng: random generator (seeded by the caller).
        params: motor-control parameters.
    """

    def __init__(
        self,
        inertia_kgm2: np.ndarray,
        impairment: float,
        dt_s: float,
        rng: np.random.Generator,
        params: MotorControl | None = None,
    ) -> None:
        self.params = params or MotorControl()
        p = self.params
        self.n = len(inertia_kgm2)
        omega = 2.0 * math.pi * p.natural_frequency_hz
        self.kp = np.asarray(inertia_kgm2) * omega**2
        self.kd = np.asarray(inertia_kgm2) * 2.0 * p.damping_ratio * omega
        self.ki = self.kp / p.adaptation_time_s
        self.capacity = 1.0 - impairment
        self.dt_s = dt_s
        self.rng = rng
        self._alpha = dt_s / (p.activation_time_constant_s + dt_s)
        self._history = _History(max(1, round(p.feedback_delay_s / dt_s)), self.n)
        self._integral = np.zeros(self.n)
        self._torque = np.zeros(self.n)
        self._noise_scale = p.noise_nm * math.sqrt(p.activation_time_constant_s / dt_s)

    def reset(self, theta: np.ndarray) -> None:
        self._history.fill(theta)
        self._integral[:] = 0.0
        self._torque[:] = 0.0

    def step(
        self,
        theta: np.ndarray,
        dtheta: np.ndarray,
        target: np.ndarray,
        dtarget: np.ndarray,
        gravity_nm: np.ndarray,
    ) -> np.ndarray:
        """tau_b for this tick [N m], shape (n,).

        Args:
            theta, dtheta: true joint angles [rad] and rates [rad/s] (the body's own sense).
            target, dtarget: the (anticipated) target and its rate.
            gravity_nm: the person's internal estimate of their limb's gravity torque [N m].
        """
        p = self.params
        delayed_theta, delayed_dtheta = self._history.push(theta, dtheta)
        if self.capacity <= 0.0:
            self._torque[:] = 0.0
            return self._torque
        error = target - delayed_theta
        self._integral += self.ki * error * self.dt_s
        limit = p.strength_nm * self.capacity
        np.clip(self._integral, -limit, limit, out=self._integral)
        drive = (
            gravity_nm * (1.0 + p.internal_model_error)
            + self.kp * error
            + self.kd * (dtarget - delayed_dtheta)
            + self._integral
        )
        drive *= self.capacity
        noise = self.rng.standard_normal(self.n) * (
            self._noise_scale + p.signal_noise_fraction * np.abs(drive)
        )
        np.clip(drive + noise, -limit, limit, out=drive)
        self._torque += self._alpha * (drive - self._torque)
        return self._torque
