"""The Myoshirt's force controllers DF, DFF and IF (paper 000, II-D, eq. 7-14).

All three take the error of eq. 7, e = F_ga - F_a, with the 3 N deadband within which the
controller is deactivated (paper Fig. 5 caption), through the PI law of eq. 8. DF and DFF
command a force at the spool (the drive turns it into motor current); IF commands a spool
velocity to the drive's speed loop. Pure: plain numbers in (``ForceInput``), a ``DriveRequest``
out; nothing here reads the simulator.

How the default gains follow from the plant is in ``sim.devices.myoshirt_model.design_gains``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

DEADBAND_N = 3.0
"""Force error below which the controllers are inactive [N] (paper Fig. 5 caption)."""

STICTION_FEEDFORWARD_N = 20.0
"""Eq. 11, static branch [N]."""
STICTION_SPEED_RAD_S = 0.59
"""Eq. 11, speed below which the static branch applies [rad/s]."""
VISCOUS_FEEDFORWARD_N_S = 0.93
"""Eq. 11, viscous slope [N s/rad]."""
COULOMB_FEEDFORWARD_N = 10.6
"""Eq. 11, kinetic offset [N]."""

ControllerName = Literal["DF", "DFF", "IF", "unpowered"]
CONTROLLERS: tuple[ControllerName, ...] = ("unpowered", "DF", "DFF", "IF")


class GainError(ValueError):
    """A controller gain outside its valid range."""


def _check_gain(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GainError(f"{name} must be a number, got {type(value).__name__}")
    if not (math.isfinite(value) and value >= 0.0):
        raise GainError(f"{name} must be a finite number >= 0, got {value}")


def deadband(error_n: float, width_n: float = DEADBAND_N) -> float:
    """Force error with the deadband removed [N].

    The paper says only that the controller is deactivated within |e| < 3 N. A plain cut
    would make the error jump from 0 to 3 N at the edge and kick the PI; shifting the error by
    the band keeps the controller inactive inside it and continuous at its edge.
    """
    if error_n > width_n:
        return error_n - width_n
    if error_n < -width_n:
        return error_n + width_n
    return 0.0


def friction_feedforward(spool_velocity_rad_s: float) -> float:
    """Identified Bowden-cable friction, eq. 11 [N], applied as printed in the paper.

    20 N if omega_m <= 0.59 1/s, else 0.93 N s * omega_m + 10.6 N. The paper's omega_m is read
    as the spool (gearbox output) speed in rad/s: the identified slope and threshold only give
    forces of the size the paper reports for spool speeds, not for motor-shaft speeds of
    thousands of rpm. As printed, the static branch also covers unwinding (omega_m < 0), where
    friction actually opposes the cable running out; the model was identified lifting a weight
    and is used here exactly as identified.
    """
    if spool_velocity_rad_s <= STICTION_SPEED_RAD_S:
        return STICTION_FEEDFORWARD_N
    return VISCOUS_FEEDFORWARD_N_S * spool_velocity_rad_s + COULOMB_FEEDFORWARD_N


class PI:
    """PI law of eq. 8 with conditional-integration anti-windup.

    Args:
        kp: proportional gain P_i [output/input].
        ki: integral gain I_i [output/(input s)].
        output_limit: upper bound of what the drive can deliver [output unit].
        output_floor: lower bound [output unit]; None means -output_limit. The integrator
            stops growing while the total output lies beyond a bound in the direction of the
            error.
    """

    def __init__(
        self, kp: float, ki: float, output_limit: float, output_floor: float | None = None
    ) -> None:
        for name, value in (("kp", kp), ("ki", ki), ("output_limit", output_limit)):
            _check_gain(name, value)
        floor = -output_limit if output_floor is None else output_floor
        if not (math.isfinite(floor) and floor <= output_limit):
            raise GainError(f"output_floor must be finite and <= output_limit, got {floor}")
        self.kp, self.ki = float(kp), float(ki)
        self.output_limit, self.output_floor = float(output_limit), float(floor)
        self.integral = 0.0

    def reset(self) -> None:
        """Clear the integrator (controller deactivated or re-engaged)."""
        self.integral = 0.0

    def step(self, error: float, dt_s: float, offset: float = 0.0) -> float:
        """u_fb for ``error`` over ``dt_s`` [s].

        ``offset`` is the feed-forward the output is added to: the anti-windup test is on the
        total the drive receives, not on u_fb alone.
        """
        candidate = self.integral + self.ki * error * dt_s
        total = self.kp * error + candidate + offset
        saturating = (total > self.output_limit and error > 0.0) or (
            total < self.output_floor and error < 0.0
        )
        if not saturating:
            self.integral = candidate
        return self.kp * error + self.integral


@dataclass(frozen=True)
class ForceGains:
    """PI gains of the force loop, eq. 8.

    Attributes:
        kp: P_i; [N/N] for DF/DFF, [(rad/s)/(N m)] for IF.
        ki: I_i; [N/(N s)] for DF/DFF, [(rad/s)/(N m s)] for IF.
    """

    kp: float
    ki: float

    def __post_init__(self) -> None:
        _check_gain("kp", self.kp)
        _check_gain("ki", self.ki)


@dataclass(frozen=True)
class ForceInput:
    """What a Myoshirt force controller sees each tick (measurements only).

    Attributes:
        reference_n: F_ga, the reference force [N] (GA estimator or a testbench profile).
        measured_n: F_a, load-cell force near the arm anchor [N].
        spool_velocity_rad_s: omega_m from the motor encoder, at the spool [rad/s].
        elevation_rate_rad_s: d(theta_a)/dt from the IMU [rad/s].
        lever_arm_m: c sin(rho), the tendon's moment arm at the measured elevation [m].
    """

    reference_n: float
    measured_n: float
    spool_velocity_rad_s: float
    elevation_rate_rad_s: float
    lever_arm_m: float


@dataclass(frozen=True)
class DriveRequest:
    """Controller output to the drive.

    Attributes:
        kind: "effort" (current control; ``value`` is the spool force [N]) or "velocity"
            (speed loop; ``value`` is the spool speed [rad/s]).
        value: the set point.
    """

    kind: Literal["effort", "velocity"]
    value: float


def _tension_command(force_n: float, limit_n: float) -> float:
    """A tension command within 0..limit [N].

    The paper leaves the sign open. A tendon only pulls: a negative drive force cannot reach
    the arm, it only winds the cable off the spool into slack, which the next rise in the
    reference then has to take up at speed and slams into the tendon. So DF and DFF command
    tensions, and their integrators stop at both bounds.
    """
    return max(0.0, min(limit_n, force_n))


class _CurrentForceLoop:
    """PI on the deadbanded force error plus a feed-forward force, current-controlled, bounded
    to 0..force_limit_n. DF and DFF differ only in the feed-forward (``feedforward_n``).

    Args:
        gains: the controller's P and I.
        force_limit_n: largest spool force the drive delivers [N] (anti-windup bound).
    """

    name = ""

    def __init__(self, gains: ForceGains, force_limit_n: float) -> None:
        self.pi = PI(gains.kp, gains.ki, force_limit_n, output_floor=0.0)

    def set_gains(self, gains: ForceGains) -> None:
        """New P and I; the integrator keeps its value so the output does not jump."""
        self.pi.kp, self.pi.ki = gains.kp, gains.ki

    def reset(self) -> None:
        self.pi.reset()

    def feedforward_n(self, x: ForceInput) -> float:
        """The feed-forward force of this tick [N]."""
        raise NotImplementedError

    def step(self, x: ForceInput, dt_s: float) -> DriveRequest:
        """Spool force for this tick [N]."""
        error = deadband(x.reference_n - x.measured_n)
        feedforward = self.feedforward_n(x)
        force = self.pi.step(error, dt_s, feedforward) + feedforward
        return DriveRequest("effort", _tension_command(force, self.pi.output_limit))


class DirectForce(_CurrentForceLoop):
    """DF, eq. 9: F_DF = F_fb + F_ga, with the GA reference F_ga as the feed-forward.

    Args:
        gains: P_DF, I_DF.
        force_limit_n: largest spool force the drive delivers [N] (anti-windup bound).
    """

    name = "DF"

    def feedforward_n(self, x: ForceInput) -> float:
        return x.reference_n


class DirectForceFriction(_CurrentForceLoop):
    """DFF, eq. 10-11: F_DFF = F_fb + F_ff(omega_m), with the friction model as the feed-forward.

    Eq. 10 is implemented as printed: the friction model replaces, rather than adds to, DF's
    F_ga feed-forward, so the force itself comes from the PI and F_ff.

    Args:
        gains: P_DFF, I_DFF.
        force_limit_n: largest spool force the drive delivers [N] (anti-windup bound).
    """

    name = "DFF"

    def feedforward_n(self, x: ForceInput) -> float:
        return friction_feedforward(x.spool_velocity_rad_s)


class IndirectForce:
    """IF, eq. 12-14: admittance on the torque error, plus velocity feed-forward K_s.

    omega_IF = PI(c sin(rho) e) + K_s d(theta_a)/dt (eq. 13-14), sent to the drive's speed loop.

    Args:
        gains: P_IF, I_IF on the torque error.
        feedforward_gain: K_s [(rad/s spool)/(rad/s arm)].
        speed_limit_rad_s: largest spool speed of the drive [rad/s] (anti-windup bound).
    """

    name = "IF"

    def __init__(
        self, gains: ForceGains, feedforward_gain: float, speed_limit_rad_s: float
    ) -> None:
        self.pi = PI(gains.kp, gains.ki, speed_limit_rad_s)
        _check_gain("feedforward_gain", feedforward_gain)
        self.feedforward_gain = float(feedforward_gain)

    def set_gains(self, gains: ForceGains, feedforward_gain: float) -> None:
        """New P_IF, I_IF and K_s; the integrator keeps its value."""
        _check_gain("feedforward_gain", feedforward_gain)
        self.pi.kp, self.pi.ki = gains.kp, gains.ki
        self.feedforward_gain = feedforward_gain

    def reset(self) -> None:
        self.pi.reset()

    def step(self, x: ForceInput, dt_s: float) -> DriveRequest:
        """Spool speed set point for this tick [rad/s].

        Inside the 3 N deadband the controller is deactivated (paper, Fig. 5): the error is
        zero there and the integral is cleared, because IF's integral is a spool *speed*; held,
        it would keep winding the tendon inside the band (at the band's edge the error is
        continuous, so leaving the band starts from zero speed feedback). The same clearing
        is the anti-windup on the tendon's own bound: tension cannot fall below zero, so while
        the load cell reads less than the deadband an unwinding integral is cleared, or it
        would keep paying out slack for as long as the reference stays at zero.
        """
        if x.measured_n < DEADBAND_N and self.pi.integral < 0.0:
            self.pi.integral = 0.0
        if abs(x.reference_n - x.measured_n) <= DEADBAND_N:
            self.pi.integral = 0.0
        torque_error = x.lever_arm_m * deadband(x.reference_n - x.measured_n)
        feedforward = self.feedforward_gain * x.elevation_rate_rad_s
        omega = self.pi.step(torque_error, dt_s, feedforward) + feedforward
        return DriveRequest("velocity", omega)
