"""Kinematics, ranges of motion and rigid-body dynamics of the 4-DOF cable-driven exoskeleton.

Paper 002 (Wang, Li, Chen, Zhang), sec. II-B. The chain uses the modified (Craig) Denavit-Hartenberg
convention of eq. 1-2, ``T_i^{i-1} = Screw(X, a_{i-1}, alpha_{i-1}) Screw(Z, d_i, theta_i)``, with
the parameters of Table I:

    i  a_{i-1}  alpha_{i-1}  d_i  theta_i
    1  0        0            0    q1   shoulder flexion/extension
    2  0        -pi/2        0    q2   shoulder adduction/abduction
    3  0        +pi/2        0    q3   shoulder lateral/medial motion
    4  l_1      -pi/2        0    q4   elbow flexion/extension
    5  l_2      0            0    0    grip point

Frames 0..3 share their origin at the gleno-humeral centre; the upper arm lies along x_3 (the
elbow is at l_1 x_3) and the forearm along x_4. The shoulder rotation is therefore
R_3 = Rz(q1) Ry(q2) Rz(q3), a Z-Y-Z Euler sequence: at q2 = 0 the axes z_1 and z_3 coincide and
only q1 + q3 is observable in the pose. That is a coordinate singularity of Table I, not of the
cable mechanism (the cuffs are driven by a physical moment that does not care how the
orientation is parametrised); see ``sim/control/cable4_cables.py`` for what it means for force
closure.

Mounting (chosen, the paper gives none): frame 0 has x_0 pointing down along gravity, y_0
forward and z_0 lateral (a right arm), so q = 0 is the arm hanging, q1 > 0 is flexion (forward),
q2 < 0 is abduction (lateral) and q4 > 0 bends the forearm medially, towards the belly, which is
elbow flexion of a humerus held in 90 deg internal rotation (how a hanging humanoid arm rests
with its elbow axis pointing forward).

Wearer lengths: l_1 is the upper-arm length (shoulder to elbow joint centre); l_2 is the elbow
to the grip point, taken as the forearm length plus the hand's centre of mass (de Leva: 79 % of
wrist-to-MET3 for men), which is where a power grip holds a handle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np

from sim.anthropometry import GRAVITY_M_S2, Arm

N_JOINTS = 4

JOINT_LABELS: tuple[str, ...] = (
    "shoulder_flexion_extension",
    "shoulder_adduction_abduction",
    "shoulder_lateral_medial_rotation",
    "elbow_flexion_extension",
)
"""Table II's joint motions, in the order q1..q4."""


class Cable4KinematicsError(ValueError):
    """A kinematic or dynamic parameter outside the range the model describes."""


@dataclass(frozen=True)
class DHRow:
    """One row of a modified DH table (eq. 2).

    Attributes:
        a_m: a_{i-1}, distance z_{i-1} -> z_i along x_{i-1} [m].
        alpha_rad: alpha_{i-1}, angle z_{i-1} -> z_i about x_{i-1} [rad].
        d_m: d_i, distance x_{i-1} -> x_i along z_i [m].
        is_joint: True if theta_i is a joint variable, False for a fixed frame (theta_i = 0).
    """

    a_m: float
    alpha_rad: float
    d_m: float
    is_joint: bool


@dataclass(frozen=True)
class DHParameters:
    """Table I for one wearer.

    Attributes:
        l1_m: upper-arm length, shoulder to elbow centre [m], 0.15..0.50.
        l2_m: elbow centre to grip point [m], 0.15..0.55.
    """

    l1_m: float
    l2_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.l1_m) and 0.15 <= self.l1_m <= 0.50):
            raise Cable4KinematicsError(f"l1_m must be within 0.15..0.50 m, got {self.l1_m}")
        if not (math.isfinite(self.l2_m) and 0.15 <= self.l2_m <= 0.55):
            raise Cable4KinematicsError(f"l2_m must be within 0.15..0.55 m, got {self.l2_m}")

    @property
    def rows(self) -> tuple[DHRow, ...]:
        """Table I, rows i = 1..5."""
        half_pi = math.pi / 2.0
        return (
            DHRow(0.0, 0.0, 0.0, True),
            DHRow(0.0, -half_pi, 0.0, True),
            DHRow(0.0, half_pi, 0.0, True),
            DHRow(self.l1_m, -half_pi, 0.0, True),
            DHRow(self.l2_m, 0.0, 0.0, False),
        )

    @staticmethod
    def of_arm(arm: Arm) -> DHParameters:
        """l_1 = upper-arm length, l_2 = forearm length + hand CoM (the grip point)."""
        return DHParameters(l1_m=arm.upper_arm.length_m, l2_m=arm.forearm.length_m + arm.hand.com_m)


def dh_transform(a_m: float, alpha_rad: float, d_m: float, theta_rad: float) -> np.ndarray:
    """Homogeneous transform T_i^{i-1} of eq. 2, shape (4, 4)."""
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    return np.array(
        [
            [ct, -st, 0.0, a_m],
            [st * ca, ct * ca, -sa, -d_m * sa],
            [st * sa, ct * sa, ca, d_m * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors, (3,); np.cross costs ~20x more for a single pair."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _as_q(q: Sequence[float] | np.ndarray) -> np.ndarray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (N_JOINTS,):
        raise Cable4KinematicsError(f"q must have shape ({N_JOINTS},), got {qa.shape}")
    return qa


def forward_kinematics(q: Sequence[float] | np.ndarray, dh: DHParameters) -> list[np.ndarray]:
    """Frames 1..5 in frame 0, eq. 3: ``frames[i - 1] = T_i^0``, each of shape (4, 4).

    Args:
        q: joint angles (q1, q2, q3, q4) [rad].
        dh: Table I for the wearer.
    """
    qa = _as_q(q)
    frames: list[np.ndarray] = []
    t = np.eye(4)
    joint = 0
    for row in dh.rows:
        theta = 0.0
        if row.is_joint:
            theta = float(qa[joint])
            joint += 1
        t = t @ dh_transform(row.a_m, row.alpha_rad, row.d_m, theta)
        frames.append(t)
    return frames


# -- ranges of motion ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RangeOfMotion:
    """Joint limits (Table II).

    Attributes:
        lower_rad: lower limit of q1..q4 [rad].
        upper_rad: upper limit of q1..q4 [rad].
    """

    lower_rad: tuple[float, float, float, float]
    upper_rad: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        for name, v in (("lower_rad", self.lower_rad), ("upper_rad", self.upper_rad)):
            if len(v) != N_JOINTS or not all(math.isfinite(x) for x in v):
                raise Cable4KinematicsError(f"{name} must be {N_JOINTS} finite angles, got {v}")
        for i, (lo, hi) in enumerate(zip(self.lower_rad, self.upper_rad, strict=True)):
            if not lo < hi:
                raise Cable4KinematicsError(
                    f"lower_rad[{i}] must be below upper_rad[{i}], got {lo} >= {hi}"
                )

    @staticmethod
    def from_degrees(lower_deg: Sequence[float], upper_deg: Sequence[float]) -> RangeOfMotion:
        """Build from limits in degrees (the paper's unit)."""
        lo = tuple(math.radians(v) for v in lower_deg)
        hi = tuple(math.radians(v) for v in upper_deg)
        return RangeOfMotion(lo, hi)  # type: ignore[arg-type]

    def contains(self, q: Sequence[float] | np.ndarray, tol_rad: float = 1e-9) -> bool:
        """True if every joint of ``q`` [rad] is within its range (``tol_rad`` slack)."""
        qa = _as_q(q)
        return bool(
            np.all(qa >= np.asarray(self.lower_rad) - tol_rad)
            and np.all(qa <= np.asarray(self.upper_rad) + tol_rad)
        )


TABLE_II = RangeOfMotion.from_degrees((-50.0, -45.0, 0.0, 0.0), (50.0, 45.0, 45.0, 70.0))
"""Ranges of motion of the exoskeleton (paper Table II), q1..q4."""


@dataclass(frozen=True)
class TrajectoryRefusal:
    """Why a joint path may not be played.

    Attributes:
        sample: index of the first offending sample in the path.
        joint: offending joint index 0..3, or None when the pose is outside the workspace.
        value_deg: the offending joint angle [deg] (None for a workspace refusal).
        lower_deg, upper_deg: the allowed range of that joint [deg] (None for a workspace refusal).
        message: human-readable reason naming all of the above.
    """

    sample: int
    joint: int | None
    value_deg: float | None
    lower_deg: float | None
    upper_deg: float | None
    message: str

    def __str__(self) -> str:
        return self.message


class WorkspaceCheck(Protocol):
    """A pose test beyond the joint ranges (e.g. the force-closure workspace of the cables)."""

    def refusal(self, q: np.ndarray) -> str | None:
        """None if the pose ``q`` [rad] (4,) is admissible, else the reason."""
        ...


def check_trajectory(
    q_path: np.ndarray | Sequence[Sequence[float]],
    rom: RangeOfMotion = TABLE_II,
    workspace: WorkspaceCheck | None = None,
    tol_rad: float = 1e-9,
) -> TrajectoryRefusal | None:
    """Check a sampled joint path before it is played (paper sec. II-B, last paragraph).

    The paper checks "whether the trajectory is in the workspace of exoskeleton" before
    training. Samples are checked in order against Table II and then against ``workspace``
    (normally ``cable4_cables.ForceClosureWorkspace``); the first failure is returned. The
    caller samples the path densely enough (e.g. at the control rate) - nothing is checked
    between samples.

    Args:
        q_path: joint angles [rad], shape (N, 4).
        rom: joint ranges.
        workspace: optional pose test; None skips it.
        tol_rad: slack on the joint limits, so that a path ending exactly on a limit passes [rad].

    Returns:
        None if every sample is admissible, else the first refusal.
    """
    path = np.asarray(q_path, dtype=float)
    if path.ndim != 2 or path.shape[1] != N_JOINTS or path.shape[0] == 0:
        raise Cable4KinematicsError(f"q_path must have shape (N>=1, {N_JOINTS}), got {path.shape}")
    if not np.all(np.isfinite(path)):
        bad = int(np.argwhere(~np.isfinite(path))[0, 0])
        return TrajectoryRefusal(bad, None, None, None, None, f"sample {bad}: non-finite angle")
    lo = np.asarray(rom.lower_rad) - tol_rad
    hi = np.asarray(rom.upper_rad) + tol_rad
    outside = (path < lo) | (path > hi)
    first_rom = int(np.argmax(outside.any(axis=1))) if outside.any() else None
    for k in range(path.shape[0] if workspace is not None else 0):
        if first_rom is not None and k >= first_rom:
            break
        reason = workspace.refusal(path[k])  # type: ignore[union-attr]
        if reason is not None:
            return TrajectoryRefusal(k, None, None, None, None, f"sample {k}: {reason}")
    if first_rom is None:
        return None
    j = int(np.argmax(outside[first_rom]))
    value_deg = math.degrees(path[first_rom, j])
    lower_deg, upper_deg = math.degrees(rom.lower_rad[j]), math.degrees(rom.upper_rad[j])
    return TrajectoryRefusal(
        first_rom,
        j,
        value_deg,
        lower_deg,
        upper_deg,
        f"sample {first_rom}: q{j + 1} ({JOINT_LABELS[j]}) = {value_deg:.2f} deg is outside "
        f"the Table II range [{lower_deg:.1f}, {upper_deg:.1f}] deg",
    )


# -- rigid-body dynamics of the worn arm (eq. 4) ------------------------------------------------


@dataclass(frozen=True)
class RigidBody:
    """One rigid segment attached to a DH frame.

    Attributes:
        frame: DH frame the body is fixed to, 3 (upper arm) or 4 (forearm, hand).
        mass_kg: [kg], > 0.
        com_m: centre of mass in that frame [m], (3,).
        inertia_kgm2: principal moments about the CoM along the frame's x, y, z [kg m^2].
    """

    frame: int
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_kgm2: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.frame not in (3, 4):
            raise Cable4KinematicsError(f"frame must be 3 or 4, got {self.frame}")
        if not (math.isfinite(self.mass_kg) and 0.0 < self.mass_kg <= 20.0):
            raise Cable4KinematicsError(f"mass_kg must be within (0, 20] kg, got {self.mass_kg}")
        if len(self.com_m) != 3 or not all(math.isfinite(c) for c in self.com_m):
            raise Cable4KinematicsError(f"com_m must be 3 finite values, got {self.com_m}")
        i = self.inertia_kgm2
        if len(i) != 3 or not all(math.isfinite(v) and v > 0.0 for v in i):
            raise Cable4KinematicsError(f"inertia_kgm2 must be 3 positive values, got {i}")
        if i[0] + i[1] < i[2] or i[1] + i[2] < i[0] or i[0] + i[2] < i[1]:
            raise Cable4KinematicsError(f"inertia_kgm2 violates the triangle inequality: {i}")


@dataclass(frozen=True)
class ArmDynamics:
    """Segment masses and inertias of the worn arm, in the DH frames, plus gravity.

    de Leva's principal axes are mapped to the frames so that the segments' transverse
    (medio-lateral) axis is the elbow axis, as in anatomy: upper arm (x_3, y_3, z_3) =
    (longitudinal, transverse, sagittal); forearm and hand (x_4, y_4, z_4) = (longitudinal,
    sagittal, transverse), because the elbow axis is y_3 = z_4.

    Attributes:
        dh: Table I of the same wearer.
        bodies: segments (upper arm on frame 3; forearm and hand on frame 4).
        gravity_m_s2: gravitational acceleration in frame 0 [m/s^2], (3,): +x_0 is down.
    """

    dh: DHParameters
    bodies: tuple[RigidBody, ...]
    gravity_m_s2: tuple[float, float, float] = field(default=(GRAVITY_M_S2, 0.0, 0.0))

    def __post_init__(self) -> None:
        if not self.bodies:
            raise Cable4KinematicsError("bodies must hold at least one segment")
        g = self.gravity_m_s2
        if len(g) != 3 or not all(math.isfinite(v) for v in g) or math.hypot(*g) > 30.0:
            raise Cable4KinematicsError(f"gravity_m_s2 must be 3 finite values, |g| <= 30, got {g}")

    @staticmethod
    def of_arm(arm: Arm) -> ArmDynamics:
        """Upper arm, forearm and hand from the anthropometric table (sim/anthropometry.py)."""
        ua, fa, hd = arm.upper_arm, arm.forearm, arm.hand
        dh = DHParameters.of_arm(arm)

        def axes_upper(s: tuple[float, float, float]) -> tuple[float, float, float]:
            sag, trans, lon = s
            return (lon, trans, sag)

        def axes_fore(s: tuple[float, float, float]) -> tuple[float, float, float]:
            sag, trans, lon = s
            return (lon, sag, trans)

        return ArmDynamics(
            dh=dh,
            bodies=(
                RigidBody(3, ua.mass_kg, (ua.com_m, 0.0, 0.0), axes_upper(ua.inertia_kgm2)),
                RigidBody(4, fa.mass_kg, (fa.com_m, 0.0, 0.0), axes_fore(fa.inertia_kgm2)),
                RigidBody(
                    4, hd.mass_kg, (fa.length_m + hd.com_m, 0.0, 0.0), axes_fore(hd.inertia_kgm2)
                ),
            ),
        )


def joint_axes(
    q: Sequence[float] | np.ndarray, dh: DHParameters
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Joint axes and origins in frame 0.

    Returns:
        z: unit joint axes z_1..z_4, shape (4, 3).
        o: joint origins o_1..o_4 [m], shape (4, 3).
        frames: the forward-kinematics frames T_1^0..T_5^0.
    """
    frames = forward_kinematics(q, dh)
    z = np.array([frames[i][:3, 2] for i in range(N_JOINTS)])
    o = np.array([frames[i][:3, 3] for i in range(N_JOINTS)])
    return z, o, frames


@dataclass(frozen=True, eq=False)
class ArmLoads:
    """What the cables must supply to move the arm (eq. 4 with tau_a = tau_d = 0).

    Attributes:
        joint_torque_nm: tau_c = M(q) qdd + C(q, qd) + G(q) [N m], (4,).
        shoulder_moment_nm: the moment about the shoulder centre, in frame 0, that the
            shoulder must pass to the upper arm [N m], (3,). ``joint_torque_nm[j] =
            z_j . shoulder_moment_nm`` for j = 1..3; unlike the joint torques it is well defined
            at Table I's q2 = 0 gimbal singularity.
    """

    joint_torque_nm: np.ndarray
    shoulder_moment_nm: np.ndarray


def arm_loads(
    q: Sequence[float] | np.ndarray,
    qd: Sequence[float] | np.ndarray,
    qdd: Sequence[float] | np.ndarray,
    arm: ArmDynamics,
) -> ArmLoads:
    """Newton-Euler inverse dynamics of the worn arm in frame 0 (eq. 4).

    Velocities and accelerations propagate out along the chain (gravity enters as an upward
    acceleration of the base); joint j's torque is the moment about o_j of the inertial
    forces of every segment distal to it, projected on z_j. q1..q3 share o_j (the shoulder
    centre) and their distal segments, so that moment is one vector, the shoulder moment.

    Args:
        q: [rad], qd: [rad/s], qdd: [rad/s^2], each (4,).
        arm: segment parameters.
    """
    qa, qda, qdda = _as_q(q), _as_q(qd), _as_q(qdd)
    z, o, frames = joint_axes(qa, arm.dh)
    g = np.asarray(arm.gravity_m_s2)
    omega = np.zeros(3)
    alpha = np.zeros(3)
    acc_o = -g
    omegas, alphas, accs = [], [], []
    prev_o = o[0]
    for j in range(N_JOINTS):
        # Origin acceleration from the previous link's motion, before joint j adds its rotation.
        r = o[j] - prev_o
        acc_o = acc_o + cross3(alpha, r) + cross3(omega, cross3(omega, r))
        alpha = alpha + z[j] * qdda[j] + cross3(omega, z[j] * qda[j])
        omega = omega + z[j] * qda[j]
        omegas.append(omega)
        alphas.append(alpha)
        accs.append(acc_o)
        prev_o = o[j]
    shoulder = np.zeros(3)
    elbow = np.zeros(3)
    for body in arm.bodies:
        k = body.frame - 1
        rot = frames[k][:3, :3]
        c = frames[k][:3, 3] + rot @ np.asarray(body.com_m)
        rc = c - o[k]
        w, a = omegas[k], alphas[k]
        acc_c = accs[k] + cross3(a, rc) + cross3(w, cross3(w, rc))
        inertia = rot @ np.diag(body.inertia_kgm2) @ rot.T
        force = body.mass_kg * acc_c
        moment = inertia @ a + cross3(w, inertia @ w)
        shoulder += cross3(c - o[0], force) + moment
        if k == 3:
            elbow += cross3(c - o[3], force) + moment
    tau = np.array([z[0] @ shoulder, z[1] @ shoulder, z[2] @ shoulder, z[3] @ elbow])
    return ArmLoads(joint_torque_nm=tau, shoulder_moment_nm=shoulder)


def inverse_dynamics(
    q: Sequence[float] | np.ndarray,
    qd: Sequence[float] | np.ndarray,
    qdd: Sequence[float] | np.ndarray,
    arm: ArmDynamics,
) -> np.ndarray:
    """Joint torques M(q) qdd + C(q, qd) + G(q) of eq. 4 [N m], shape (4,).

    The left-hand side of eq. 4 without tau_a and tau_d, i.e. the control torque tau_c the
    cables must supply to move the passive arm along (q, qd, qdd); see ``arm_loads``.
    """
    return arm_loads(q, qd, qdd, arm).joint_torque_nm


def gravity_torque(q: Sequence[float] | np.ndarray, arm: ArmDynamics) -> np.ndarray:
    """Gravity term G(q) of eq. 4 [N m], shape (4,).

    G = dV/dq with V = -sum_b m_b g . c_b(q): the torque the cables must supply to hold the
    arm still. Equal to ``inverse_dynamics(q, 0, 0, arm)``; written out because it is the
    feedforward used at rest and cheap enough for workspace sweeps:
    ``G_j = -z_j . sum_{b distal to j} (c_b - o_j) x m_b g``.
    """
    z, _, frames = joint_axes(q, arm.dh)
    moments = _gravity_moments(frames, arm)
    return np.array([z[j] @ moments[0 if j < 3 else 1] for j in range(N_JOINTS)])


def gravity_shoulder_moment(q: Sequence[float] | np.ndarray, arm: ArmDynamics) -> np.ndarray:
    """Moment about the shoulder centre, frame 0, that holds the arm still [N m], (3,)."""
    return _gravity_moments(forward_kinematics(q, arm.dh), arm)[0]


def _gravity_moments(frames: list[np.ndarray], arm: ArmDynamics) -> np.ndarray:
    """-sum (c_b - o) x m_b g about the shoulder (row 0) and the elbow (row 1), (2, 3)."""
    g = np.asarray(arm.gravity_m_s2)
    elbow_o = frames[3][:3, 3]
    out = np.zeros((2, 3))
    for body in arm.bodies:
        t = frames[body.frame - 1]
        c = t[:3, 3] + t[:3, :3] @ np.asarray(body.com_m)
        out[0] -= cross3(c, body.mass_kg * g)
        if body.frame == 4:
            out[1] -= cross3(c - elbow_o, body.mass_kg * g)
    return out


def potential_energy(q: Sequence[float] | np.ndarray, arm: ArmDynamics) -> float:
    """Gravitational potential energy of the arm relative to the shoulder centre [J]."""
    frames = forward_kinematics(q, arm.dh)
    g = np.asarray(arm.gravity_m_s2)
    v = 0.0
    for body in arm.bodies:
        t = frames[body.frame - 1]
        c = t[:3, 3] + t[:3, :3] @ np.asarray(body.com_m)
        v -= body.mass_kg * float(g @ c)
    return v


# -- one-pass evaluation for the control loop -----------------------------------------------------


_Vec3 = tuple[float, float, float]
_Mat3 = tuple[_Vec3, _Vec3, _Vec3]


def _body_wrench(
    rot: Sequence[Sequence[float]],
    mass: float,
    com: Sequence[float],
    inertia: Sequence[Sequence[float]],
    w: Sequence[float],
    a: Sequence[float],
    base: Sequence[float],
    origin: Sequence[float],
) -> tuple[_Vec3, _Vec3, _Vec3]:
    """One lumped body's Newton-Euler terms in frame 0: (c x F, moment, r_c x F).

    F = m (acc_origin + alpha x r_c + omega x (omega x r_c)) [N], moment = I alpha +
    omega x I omega [N m] with I = R I_body R^T, r_c = R com [m], c = origin + r_c [m].
    Straight-line code rather than a helper call per cross or matrix product: it runs twice
    per control tick, where the calls would cost more than the arithmetic.

    Args:
        rot: R of the body's frame, rows. mass [kg]. com: centre in the body frame [m].
        inertia: about the centre, body frame [kg m^2], rows. w: omega [rad/s].
        a: alpha [rad/s^2]. base: acceleration of the frame origin [m/s^2]. origin: [m].
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = inertia
    wx, wy, wz = w
    ax, ay, az = a
    c0, c1, c2 = com
    # r_c = R com
    px = r00 * c0 + r01 * c1 + r02 * c2
    py = r10 * c0 + r11 * c1 + r12 * c2
    pz = r20 * c0 + r21 * c1 + r22 * c2
    # omega x r_c, alpha x r_c, omega x (omega x r_c)
    ux, uy, uz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    arx, ary, arz = ay * pz - az * py, az * px - ax * pz, ax * py - ay * px
    vx, vy, vz = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
    fx = mass * (base[0] + arx + vx)
    fy = mass * (base[1] + ary + vy)
    fz = mass * (base[2] + arz + vz)
    # R I R^T v for v = alpha and v = omega
    la = (
        r00 * ax + r10 * ay + r20 * az,
        r01 * ax + r11 * ay + r21 * az,
        r02 * ax + r12 * ay + r22 * az,
    )
    lw = (
        r00 * wx + r10 * wy + r20 * wz,
        r01 * wx + r11 * wy + r21 * wz,
        r02 * wx + r12 * wy + r22 * wz,
    )
    ja = (
        i00 * la[0] + i01 * la[1] + i02 * la[2],
        i10 * la[0] + i11 * la[1] + i12 * la[2],
        i20 * la[0] + i21 * la[1] + i22 * la[2],
    )
    jw = (
        i00 * lw[0] + i01 * lw[1] + i02 * lw[2],
        i10 * lw[0] + i11 * lw[1] + i12 * lw[2],
        i20 * lw[0] + i21 * lw[1] + i22 * lw[2],
    )
    iax = r00 * ja[0] + r01 * ja[1] + r02 * ja[2]
    iay = r10 * ja[0] + r11 * ja[1] + r12 * ja[2]
    iaz = r20 * ja[0] + r21 * ja[1] + r22 * ja[2]
    iwx = r00 * jw[0] + r01 * jw[1] + r02 * jw[2]
    iwy = r10 * jw[0] + r11 * jw[1] + r12 * jw[2]
    iwz = r20 * jw[0] + r21 * jw[1] + r22 * jw[2]
    moment = (
        iax + (wy * iwz - wz * iwy),
        iay + (wz * iwx - wx * iwz),
        iaz + (wx * iwy - wy * iwx),
    )
    cx, cy, cz = origin[0] + px, origin[1] + py, origin[2] + pz
    cf = (cy * fz - cz * fy, cz * fx - cx * fz, cx * fy - cy * fx)
    rf = (py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx)
    return cf, moment, rf


@dataclass(frozen=True, eq=False)
class ChainFrames:
    """Table I's frames at one pose, evaluated once per control tick (eq. 1-3).

    The same numbers as ``forward_kinematics`` (tested), written out for Table I's fixed twists
    and offsets so that the loop does not multiply five generic 4 x 4 transforms. Held as Python
    floats, which the control loop's scalar code reads directly; the numpy forms are built on
    first use.

    Attributes:
        rotation_rows: R_1..R_4 in frame 0, each as three rows.
        elbow: origin of frame 4, the elbow centre, in frame 0 [m].
        grip: origin of frame 5, the grip point, in frame 0 [m].
    """

    rotation_rows: tuple[_Mat3, _Mat3, _Mat3, _Mat3]
    elbow: _Vec3
    grip: _Vec3

    @cached_property
    def rotations(self) -> np.ndarray:
        """R_1..R_4 in frame 0, (4, 3, 3)."""
        return np.array(self.rotation_rows)

    @cached_property
    def elbow_m(self) -> np.ndarray:
        """Origin of frame 4, the elbow centre, in frame 0 [m] (3,)."""
        return np.array(self.elbow)

    @cached_property
    def grip_m(self) -> np.ndarray:
        """Origin of frame 5, the grip point, in frame 0 [m] (3,)."""
        return np.array(self.grip)

    @property
    def axes(self) -> np.ndarray:
        """Joint axes z_1..z_4 in frame 0, (4, 3)."""
        return self.rotations[:, :, 2]

    @property
    def axis_rows(self) -> tuple[_Vec3, _Vec3, _Vec3, _Vec3]:
        """Joint axes z_1..z_4 in frame 0 as Python floats (the third columns of R_j)."""
        r1, r2, r3, r4 = self.rotation_rows
        return (
            (r1[0][2], r1[1][2], r1[2][2]),
            (r2[0][2], r2[1][2], r2[2][2]),
            (r3[0][2], r3[1][2], r3[2][2]),
            (r4[0][2], r4[1][2], r4[2][2]),
        )


def chain_frames(q: Sequence[float] | np.ndarray, dh: DHParameters) -> ChainFrames:
    """Frames of Table I at ``q`` [rad] (4,) for the wearer lengths ``dh``.

    Each row's rotation is Rx(alpha_{i-1}) Rz(theta_i) (eq. 2) with alpha = 0, -pi/2, +pi/2,
    -pi/2, multiplied out on Python floats (cheaper than numpy at 3 x 3).
    """
    q1, q2, q3, q4 = q.tolist() if isinstance(q, np.ndarray) else q
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    c3, s3 = math.cos(q3), math.sin(q3)
    c4, s4 = math.cos(q4), math.sin(q4)
    r1: _Mat3 = ((c1, -s1, 0.0), (s1, c1, 0.0), (0.0, 0.0, 1.0))
    r2 = _mul(r1, ((c2, -s2, 0.0), (0.0, 0.0, 1.0), (-s2, -c2, 0.0)))  # Rx(-pi/2) Rz(q2)
    r3 = _mul(r2, ((c3, -s3, 0.0), (0.0, 0.0, -1.0), (s3, c3, 0.0)))  # Rx(+pi/2) Rz(q3)
    r4 = _mul(r3, ((c4, -s4, 0.0), (0.0, 0.0, 1.0), (-s4, -c4, 0.0)))  # Rx(-pi/2) Rz(q4)
    l1, l2 = dh.l1_m, dh.l2_m
    elbow = (l1 * r3[0][0], l1 * r3[1][0], l1 * r3[2][0])
    grip = (elbow[0] + l2 * r4[0][0], elbow[1] + l2 * r4[1][0], elbow[2] + l2 * r4[2][0])
    return ChainFrames((r1, r2, r3, r4), elbow, grip)


def _mul(a: _Mat3, b: _Mat3) -> _Mat3:
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    return (
        (
            a00 * b00 + a01 * b10 + a02 * b20,
            a00 * b01 + a01 * b11 + a02 * b21,
            a00 * b02 + a01 * b12 + a02 * b22,
        ),
        (
            a10 * b00 + a11 * b10 + a12 * b20,
            a10 * b01 + a11 * b11 + a12 * b21,
            a10 * b02 + a11 * b12 + a12 * b22,
        ),
        (
            a20 * b00 + a21 * b10 + a22 * b20,
            a20 * b01 + a21 * b11 + a22 * b21,
            a20 * b02 + a21 * b12 + a22 * b22,
        ),
    )


class ArmLoadModel:
    """``arm_loads`` (eq. 4) with what depends only on the arm evaluated once.

    The bodies fixed to one frame are lumped into one rigid body (total mass, mass-weighted
    centre, parallel-axis inertia about it): Newton-Euler is linear in the bodies, so the
    torques are the same as summing them one by one (tested against ``arm_loads``).

    Args:
        arm: segment parameters of the worn arm.
    """

    def __init__(self, arm: ArmDynamics) -> None:
        self.arm = arm
        self._gravity = np.asarray(arm.gravity_m_s2, dtype=float)
        self._lumped: list[tuple[int, float, np.ndarray, np.ndarray]] = []
        for frame in (3, 4):
            bodies = [b for b in arm.bodies if b.frame == frame]
            if not bodies:
                continue
            mass = float(sum(b.mass_kg for b in bodies))
            com = np.asarray(sum(b.mass_kg * np.asarray(b.com_m) for b in bodies)) / mass
            inertia = np.zeros((3, 3))
            for b in bodies:
                r = np.asarray(b.com_m) - com
                inertia += np.diag(b.inertia_kgm2) + b.mass_kg * (
                    (r @ r) * np.eye(3) - np.outer(r, r)
                )
            self._lumped.append((frame, mass, com, inertia))
        self._lumped_lists = [
            (frame, float(mass), tuple(com.tolist()), inertia.tolist())
            for frame, mass, com, inertia in self._lumped
        ]
        self._gravity_tuple = tuple(float(x) for x in self._gravity)

    def loads(
        self,
        qd: Sequence[float] | np.ndarray,
        qdd: Sequence[float] | np.ndarray,
        frames: ChainFrames,
    ) -> ArmLoads:
        """Joint torques and shoulder moment for (q, qd, qdd) [rad, rad/s, rad/s^2].

        The recursion of ``arm_loads`` on Python floats: at this size a numpy call per
        3-vector operation costs more than the arithmetic.

        Args:
            qd: joint rates (4,). qdd: joint accelerations (4,).
            frames: ``chain_frames`` of the pose q.
        """
        z = frames.axis_rows
        rd = _floats(qd)
        rdd = _floats(qdd)
        gx, gy, gz = self._gravity_tuple
        # Shoulder joints share the origin (fixed), so their links' origin acceleration is -g.
        wx = wy = wz = ax = ay = az = 0.0
        for j in range(3):
            zx, zy, zz = z[j]
            jx, jy, jz = zx * rd[j], zy * rd[j], zz * rd[j]
            ax += zx * rdd[j] + wy * jz - wz * jy
            ay += zy * rdd[j] + wz * jx - wx * jz
            az += zz * rdd[j] + wx * jy - wy * jx
            wx, wy, wz = wx + jx, wy + jy, wz + jz
        ox, oy, oz = frames.elbow
        # omega x (omega x o4) and alpha x o4
        vx, vy, vz = wy * oz - wz * oy, wz * ox - wx * oz, wx * oy - wy * ox
        acc4 = (
            -gx + ay * oz - az * oy + wy * vz - wz * vy,
            -gy + az * ox - ax * oz + wz * vx - wx * vz,
            -gz + ax * oy - ay * ox + wx * vy - wy * vx,
        )
        zx, zy, zz = z[3]
        jx, jy, jz = zx * rd[3], zy * rd[3], zz * rd[3]
        a4 = (
            ax + zx * rdd[3] + wy * jz - wz * jy,
            ay + zy * rdd[3] + wz * jx - wx * jz,
            az + zz * rdd[3] + wx * jy - wy * jx,
        )
        w4 = (wx + jx, wy + jy, wz + jz)
        shoulder = [0.0, 0.0, 0.0]
        elbow = [0.0, 0.0, 0.0]
        for frame, mass, com, inertia in self._lumped_lists:
            rot = frames.rotation_rows[frame - 1]
            if frame == 3:
                w, a, base, origin = (wx, wy, wz), (ax, ay, az), (-gx, -gy, -gz), (0.0, 0.0, 0.0)
            else:
                w, a, base, origin = w4, a4, acc4, (ox, oy, oz)
            cf, moment, rf = _body_wrench(rot, mass, com, inertia, w, a, base, origin)
            for k in range(3):
                shoulder[k] += cf[k] + moment[k]
                if frame == 4:
                    elbow[k] += moment[k]
            if frame == 4:
                for k in range(3):
                    elbow[k] += rf[k]
        sx, sy, sz = shoulder
        tau = np.array(
            [zj[0] * sx + zj[1] * sy + zj[2] * sz for zj in z[:3]]
            + [z[3][0] * elbow[0] + z[3][1] * elbow[1] + z[3][2] * elbow[2]]
        )
        return ArmLoads(joint_torque_nm=tau, shoulder_moment_nm=np.array(shoulder))

    def gravity(self, frames: ChainFrames) -> ArmLoads:
        """G(q) of eq. 4 and its shoulder moment, at rest in the pose of ``frames``."""
        return self.loads(_ZEROS, _ZEROS, frames)


_ZEROS = (0.0,) * N_JOINTS


def _floats(v: Sequence[float] | np.ndarray) -> list[float]:
    """A vector as Python floats (``tolist`` for arrays: one call instead of one per entry)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
