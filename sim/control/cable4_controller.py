"""PD + feedforward control in cable-length coordinates, paper 002 eq. 9 (Fig. 4).

    u = f_d + K_p (l - l_d) + K_d (ldot - ldot_d),  clamped to [f_min, f_max] per cable

u are the commanded cable tensions [N] (the paper's "motor torque" divided by the spool
radius, which is the device's business). l and ldot are the measured free-span lengths and
velocities (from the motor encoders), l_d = cable_lengths(q_d) and ldot_d = J(q_d) qdot_d from
the planned joint trajectory ("inverse kinematics" in the paper, the length map of the cable
routing), and f_d is eq. 7-8's tension distribution of the feedforward load. The shoulder's
QP is posed in cuff-moment coordinates (``cuff_jacobian`` with the shoulder moment from
``arm_loads``): the same statics as eq. 5, J_s = J_theta E, but without Table I's rank loss at
q2 = 0, where the joint-space form would leave the torsion about the missing axis undefined.

Sign: eq. 9 prints ``K_p (l_d - l)``. In free-span coordinates a cable longer than planned
must pull harder, so the stabilising feedback is ``K_p (l - l_d)``: with tau = -J^T f the
closed loop has the joint stiffness ``J^T K_p J`` (positive definite), whereas the printed sign
would give ``-J^T K_p J``. The printed form is the same law written in motor coordinates,
where the encoder counts cable wound onto the spool, lambda = L_0 - l, and
lambda_d - lambda = l - l_d.

Feedforward torque (selectable): "inverse_dynamics" is eq. 4's M(q_d) qddot_d + C(q_d, qdot_d)
+ G(q_d) of the passive arm (tau_a = tau_d = 0), the paper's "inverse dynamic feedforward";
"gravity" is G(q_d) alone; "none" distributes zero torque, i.e. only the minimum-norm
pretension that eq. 7-8 needs to keep every cable at f_min or above.

Gains (``DEFAULT_GAINS``), from the loop linearised about poses across Table II for the
reference wearer (1.741 m, 73 kg) on the MuJoCo model's joint-space inertia:
K_p = 2000 N/m per cable gives joint stiffness J^T K_p J with modes of 0.8-7 Hz (elbow alone
about 23-32 N m/rad), well above the 0.17 Hz content of the 3 s cubic strokes. K_d = 200 N s/m
(proportional damping, zeta = (K_d / K_p) omega / 2) damps the slowest shoulder modes with
zeta of about 0.25-0.55 and the faster ones critically or more; the largest damping rate
eig(M^-1 J^T K_d J) stays near 200 1/s, a tenth of the 2 / dt = 2000 1/s that an explicit
1 kHz loop tolerates. A 1 cm length error adds 20 N, a third of the tension range. The slowest
mode sits near q2 = 0, where Table I's gimbal leaves the q1 - q3 direction without cable
stiffness at all.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from sim.control.cable4_cables import (
    ELBOW_CABLES,
    ELBOW_JOINTS,
    N_CABLES,
    CableRouting,
    RoutingKinematics,
)
from sim.control.cable4_kinematics import (
    N_JOINTS,
    ArmDynamics,
    ArmLoadModel,
    chain_frames,
)
from sim.control.cable4_tension import F_MAX_N, F_MIN_N, TensionSolver

FeedforwardMode = Literal["inverse_dynamics", "gravity", "none"]
FEEDFORWARD_MODES: tuple[FeedforwardMode, ...] = ("inverse_dynamics", "gravity", "none")


class Cable4ControlError(ValueError):
    """A controller parameter or input outside its valid range."""


def _six(name: str, v: Sequence[float], hi: float) -> tuple[float, ...]:
    if len(v) != N_CABLES or not all(math.isfinite(x) and 0.0 <= x <= hi for x in v):
        raise Cable4ControlError(f"{name} must be {N_CABLES} values within 0..{hi:g}, got {v}")
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class Cable4Gains:
    """Diagonal K_p and K_d of eq. 9, one entry per cable.

    Attributes:
        kp_n_m: length gains [N/m], each 0..50000.
        kd_ns_m: velocity gains [N s/m], each 0..5000.
    """

    kp_n_m: tuple[float, ...]
    kd_ns_m: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp_n_m", _six("kp_n_m", self.kp_n_m, 50000.0))
        object.__setattr__(self, "kd_ns_m", _six("kd_ns_m", self.kd_ns_m, 5000.0))

    @staticmethod
    def uniform(kp_n_m: float, kd_ns_m: float) -> Cable4Gains:
        """The same gains on every cable."""
        return Cable4Gains((kp_n_m,) * N_CABLES, (kd_ns_m,) * N_CABLES)


DEFAULT_GAINS = Cable4Gains.uniform(2000.0, 200.0)
"""Gains of eq. 9 (reasoning in the module docstring)."""


@dataclass(frozen=True)
class Cable4ControllerConfig:
    """Controller parameters.

    Attributes:
        gains: K_p, K_d of eq. 9.
        feedforward: one of FEEDFORWARD_MODES.
        f_min_n: lower tension limit [N] (paper: 2 N).
        f_max_n: upper tension limit [N] (paper: 60 N).
    """

    gains: Cable4Gains = field(default=DEFAULT_GAINS)
    feedforward: FeedforwardMode = "inverse_dynamics"
    f_min_n: float = F_MIN_N
    f_max_n: float = F_MAX_N

    def __post_init__(self) -> None:
        if self.feedforward not in FEEDFORWARD_MODES:
            raise Cable4ControlError(
                f"feedforward must be one of {FEEDFORWARD_MODES}, got {self.feedforward!r}"
            )
        if not (math.isfinite(self.f_min_n) and 0.0 <= self.f_min_n < 20.0):
            raise Cable4ControlError(f"f_min_n must be within 0..20 N, got {self.f_min_n}")
        if not (math.isfinite(self.f_max_n) and self.f_min_n < self.f_max_n <= 200.0):
            raise Cable4ControlError(
                f"f_max_n must be within ({self.f_min_n}, 200] N, got {self.f_max_n}"
            )


def _vec(name: str, v: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    a = np.array(v, dtype=float)
    # math.isfinite over the floats: np.all(np.isfinite(a)) costs several times more at n <= 6.
    if a.shape != (n,) or not all(map(math.isfinite, a.tolist())):
        raise Cable4ControlError(f"{name} must be {n} finite values, got shape {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class JointReference:
    """Planned joint state at this tick.

    Attributes:
        q_rad: [rad] (4,). qd_rad_s: [rad/s] (4,). qdd_rad_s2: [rad/s^2] (4,).
    """

    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_rad", _vec("q_rad", self.q_rad, N_JOINTS))
        object.__setattr__(self, "qd_rad_s", _vec("qd_rad_s", self.qd_rad_s, N_JOINTS))
        object.__setattr__(self, "qdd_rad_s2", _vec("qdd_rad_s2", self.qdd_rad_s2, N_JOINTS))

    @staticmethod
    def at_rest(q_rad: Sequence[float] | np.ndarray) -> JointReference:
        """Hold ``q_rad`` still."""
        return JointReference(np.asarray(q_rad, float), np.zeros(N_JOINTS), np.zeros(N_JOINTS))


@dataclass(frozen=True, eq=False)
class CableMeasurement:
    """Measured cable state (motor encoders mapped to free spans by the device).

    Attributes:
        length_m: free-span lengths l [m] (6,).
        velocity_m_s: dl/dt [m/s] (6,).
    """

    length_m: np.ndarray
    velocity_m_s: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "length_m", _vec("length_m", self.length_m, N_CABLES))
        object.__setattr__(self, "velocity_m_s", _vec("velocity_m_s", self.velocity_m_s, N_CABLES))


@dataclass(frozen=True, eq=False)
class Feedforward:
    """The reference side of eq. 9 at one tick.

    Attributes:
        length_m: l_d [m] (6,).
        velocity_m_s: ldot_d [m/s] (6,).
        torque_nm: feedforward joint torque [N m] (4,).
        shoulder_moment_nm: the same load at the shoulder as a moment in frame 0 [N m] (3,).
        tensions_n: f_d from eq. 7-8 [N] (6,).
        shoulder_fault, elbow_fault: the QP's fault per module, None if feasible.
    """

    length_m: np.ndarray
    velocity_m_s: np.ndarray
    torque_nm: np.ndarray
    shoulder_moment_nm: np.ndarray
    tensions_n: np.ndarray
    shoulder_fault: str | None
    elbow_fault: str | None

    @property
    def feasible(self) -> bool:
        """True if both modules' QPs were feasible."""
        return self.shoulder_fault is None and self.elbow_fault is None


@dataclass(frozen=True, eq=False)
class Cable4Command:
    """Controller output for one tick.

    Attributes:
        tensions_n: commanded tensions u [N] (6,), within [f_min, f_max].
        clamped: True where eq. 9's value lay outside [f_min, f_max] (6,).
        unclamped_n: eq. 9's value before clamping [N] (6,).
        feedforward: the reference side (l_d, ldot_d, torque, f_d, QP faults).
    """

    tensions_n: np.ndarray
    clamped: np.ndarray
    unclamped_n: np.ndarray
    feedforward: Feedforward

    @property
    def any_clamped(self) -> bool:
        """True if any cable's command was clamped (at either limit)."""
        return bool(self.clamped.any())

    @property
    def saturated(self) -> np.ndarray:
        """True where eq. 9 asked for more than f_max, (6,): the loop lacks authority there.

        Clamping at f_min is routine (the QP leaves idle cables at f_min and any negative
        correction hits it); saturation at f_max is what a supervisor should watch.
        """
        return self.unclamped_n > self.tensions_n


class Cable4Controller:
    """Eq. 9 for the six cables; holds only the QP warm starts.

    Args:
        routing: cable routing of the fitted exoskeleton (its model of the device).
        arm: the controller's model of the worn arm (anthropometric estimate).
        config: gains, feedforward mode and tension limits.
    """

    def __init__(
        self,
        routing: CableRouting,
        arm: ArmDynamics,
        config: Cable4ControllerConfig | None = None,
    ) -> None:
        self.routing = routing
        self.arm = arm
        self.config = config or Cable4ControllerConfig()
        c = self.config
        self._kp_list = list(c.gains.kp_n_m)
        self._kd_list = list(c.gains.kd_ns_m)
        self._shoulder = TensionSolver(4, 3, c.f_min_n, c.f_max_n)
        self._elbow = TensionSolver(2, 1, c.f_min_n, c.f_max_n)
        # Routing and arm constants evaluated once; one forward-kinematics pass per tick.
        self._cables = RoutingKinematics(routing)
        self._loads = ArmLoadModel(arm)
        self._arm_frames_differ = routing.dh != arm.dh
        self._zero_moment = np.zeros(3)
        self._zero_torque = np.zeros(N_JOINTS)
        self.qp_time_s = 0.0
        """Wall time spent in ``TensionSolver.solve`` by the last ``feedforward`` [s]."""

    def set_gains(self, gains: Cable4Gains) -> None:
        """Replace K_p and K_d (e.g. a live-tuned, ramped value); the QP warm starts stay."""
        self.config = Cable4ControllerConfig(
            gains=gains,
            feedforward=self.config.feedforward,
            f_min_n=self.config.f_min_n,
            f_max_n=self.config.f_max_n,
        )
        self._kp_list = list(gains.kp_n_m)
        self._kd_list = list(gains.kd_ns_m)

    def reset(self) -> None:
        """Drop the QP warm starts (call when the controller is (re)activated)."""
        self._shoulder.reset()
        self._elbow.reset()

    def feedforward(self, reference: JointReference) -> Feedforward:
        """l_d, ldot_d and f_d for the planned state (eq. 4, 7-8)."""
        q, qd = reference.q_rad, reference.qd_rad_s
        frames = chain_frames(q, self.routing.dh)
        geometry = self._cables.evaluate(frames)
        if self._arm_frames_differ:
            frames = chain_frames(q, self.arm.dh)
        jac = geometry.jacobian
        mode = self.config.feedforward
        if mode == "inverse_dynamics":
            loads = self._loads.loads(qd, reference.qdd_rad_s2, frames)
            torque, moment = loads.joint_torque_nm, loads.shoulder_moment_nm
        elif mode == "gravity":
            loads = self._loads.gravity(frames)
            torque, moment = loads.joint_torque_nm, loads.shoulder_moment_nm
        else:
            torque, moment = self._zero_torque, self._zero_moment
        # Shoulder in cuff-moment coordinates: the same statics as eq. 5, well conditioned at
        # Table I's q2 = 0 gimbal singularity, where J_s^T loses rank.
        start = time.perf_counter()
        shoulder = self._shoulder.solve(geometry.cuff_jacobian, moment)
        elbow = self._elbow.solve(jac[ELBOW_CABLES, ELBOW_JOINTS], torque[ELBOW_JOINTS])
        self.qp_time_s = time.perf_counter() - start
        return Feedforward(
            length_m=geometry.lengths_m,
            velocity_m_s=jac @ qd,
            torque_nm=torque,
            shoulder_moment_nm=moment,
            tensions_n=np.concatenate([shoulder.tensions_n, elbow.tensions_n]),
            shoulder_fault=shoulder.fault,
            elbow_fault=elbow.fault,
        )

    def compute(self, reference: JointReference, measurement: CableMeasurement) -> Cable4Command:
        """Commanded tensions for this tick (eq. 9, clamped to [f_min, f_max])."""
        ff = self.feedforward(reference)
        lo, hi = self.config.f_min_n, self.config.f_max_n
        # Per cable on Python floats (the same operations as the array expression
        # f_d + K_p (l - l_d) + K_d (ldot - ldot_d)): six entries cost less than numpy calls.
        u = [
            f + kp * (length - length_d) + kd * (speed - speed_d)
            for f, kp, length, length_d, kd, speed, speed_d in zip(
                ff.tensions_n.tolist(),
                self._kp_list,
                measurement.length_m.tolist(),
                ff.length_m.tolist(),
                self._kd_list,
                measurement.velocity_m_s.tolist(),
                ff.velocity_m_s.tolist(),
                strict=True,
            )
        ]
        return Cable4Command(
            tensions_n=np.array([min(max(x, lo), hi) for x in u]),
            clamped=np.array([x < lo or x > hi for x in u]),
            unclamped_n=np.array(u),
            feedforward=ff,
        )
