"""The Myoshirt's force controllers DF, DFF and IF (paper 000, II-D, eq. 7-14).

All three take the error of eq. 7, e = F_ga - F_a, with the 3 N deadband within which the
controller is deactivated (paper Fig. 5 caption), through the PI law of eq. 8. DF and DFF
command a force at the spool (the drive turns it into motor current); IF commands a spool
velocity to the drive's speed loop. Pure: plain numbers in, a command out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

DEADBAND_N = 3.0

ControllerName = Literal["DF", "DFF", "IF", "unpowered"]
CONTROLLERS: tuple[ControllerName, ...] = ("unpowered", "DF", "DFF", "IF")


class GainError(ValueError):
    """A controller gain outside its valid range."""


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

    The paper's omega_m is read as the spool (gearbox output) speed in rad/s: the identified
    slope 0.93 N s and threshold 0.59 1/s only give forces of the size the paper reports for
    spool speeds, not for motor-shaft speeds of thousands of rpm.
    """
    if spool_velocity_rad_s <= 0.59:
        return 20.0
    return 0.93 * spool_velocity_rad_s + 10.6


class PI:
    """PI law of eq. 8 with conditional-integration anti-windup.

    Args:
        kp: proportional gain P_i [output/input].
        ki: integral gain I_i [output/(input s)].
        output_limit: |u| bound the drive can deliver [output unit]; the integrator stops
            growing while the output would exceed it in the direction of the error.
    """

    def __init__(self, kp: float, ki: float, output_limit: float) -> None:
        for name, value in (("kp", kp), ("ki", ki), ("output_limit", output_limit)):
            if not (math.isfinite(value) and value >= 0.0):
                raise GainError(f"{name} must be a finite number >= 0, got {value}")
        self.kp, self.ki, self.output_limit = kp, ki, output_limit
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def step(self, error: float, dt_s: float, offset: float = 0.0) -> float:
        """u_fb for ``error``; ``offset`` is the feed-forward the output is added to (for the limit)."""
        candidate = self.integral + self.ki * error * dt_s
        u = self.kp * error + candidate
        total = u + offset
        saturating = (total > self.output_limit and error > 0.0) or (total < -self.output_limit and error < 0.0)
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


@dataclass(frozen=True)
class ForceInput:
    """What a Myoshirt force controller sees each tick (measurements only).

    Attributes:
        reference_n: F_ga, the reference force [N] (GA estimator or a testbench profile).
        measured_n: F_a, load-cell force near the arm anchor [N].
        spool_velocity_rad_s: omega_m from the motor encoder [rad/s].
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


class DirectForce:
    """DF, eq. 9: F_DF = F_fb + F_ga, current-controlled.

    Args:
        gains: P_DF, I_DF.
        force_limit_n: largest spool force the drive delivers [N] (anti-windup bound).
    """

    name = "DF"

    def __init__(self, gains: ForceGains, force_limit_n: float) -> None:
        self.pi = PI(gains.kp, gains.ki, force_limit_n)

    def reset(self) -> None:
        self.pi.reset()

    def step(self, x: ForceInput, dt_s: float) -> DriveRequest:
        error = deadband(x.reference_n - x.measured_n)
        return DriveRequest("effort", self.pi.step(error, dt_s, x.reference_n) + x.reference_n)


class DirectForceFriction:
    """DFF, eq. 10-11: F_DFF = F_fb + F_ff(omega_m), current-controlled."""

    name = "DFF"

    def __init__(self, gains: ForceGains, force_limit_n: float) -> None:
        self.pi = PI(gains.kp, gains.ki, force_limit_n)

    def reset(self) -> None:
        self.pi.reset()

    def step(self, x: ForceInput, dt_s: float) -> DriveRequest:
        error = deadband(x.reference_n - x.measured_n)
        feedforward = friction_feedforward(x.spool_velocity_rad_s)
        return DriveRequest("effort", self.pi.step(error, dt_s, feedforward) + feedforward)


class IndirectForce:
    """IF, eq. 12-14: admittance on the torque error, plus velocity feed-forward K_s.

    omega_IF = PI(c sin(rho) e) + K_s d(theta_a)/dt, sent to the drive's speed loop.

    Args:
        gains: P_IF, I_IF on the torque error.
        feedforward_gain: K_s [(rad/s spool)/(rad/s arm)].
        speed_limit_rad_s: largest spool speed of the drive [rad/s] (anti-windup bound).
    """

    name = "IF"

    def __init__(self, gains: ForceGains, feedforward_gain: float, speed_limit_rad_s: float) -> None:
        self.pi = PI(gains.kp, gains.ki, speed_limit_rad_s)
        if not (math.isfinite(feedforward_gain) and feedforward_gain >= 0.0):
            raise GainError(f"feedforward_gain must be a finite number >= 0, got {feedforward_gain}")
        self.feedforward_gain = feedforward_gain

    def reset(self) -> None:
        self.pi.reset()

    def step(self, x: ForceInput, dt_s: float) -> DriveRequest:
        torque_error = x.lever_arm_m * deadband(x.reference_n - x.measured_n)
        feedforward = self.feedforward_gain * x.elevation_rate_rad_s
        return DriveRequest("velocity", self.pi.step(torque_error, dt_s, feedforward) + feedforward)
