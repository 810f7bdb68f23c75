"""RAUPEX shoulder/elbow chain dynamics (Tran & Tran, eq. 1-5) and plant constants.

The chain is planar: joint 1 is shoulder flexion/extension, joint 2 elbow flexion/extension, both
about parallel axes normal to the sagittal plane. Angles are zero with the arm hanging straight
down and positive in flexion, so gravity acts through ``sin`` as in eq. 4. The absolute angle of
the forearm from the vertical is ``theta_1 + theta_2``.

Eq. 1 of the paper::

    M(theta) ddtheta + C(theta, dtheta) dtheta + G(theta) = tau - tau_F - tau_O

Link parameters are those of the combined operator + RAUPEX links (m_1 = m_O1 + m_R1, ...); build
them from parts with :func:`combine`. ``tau_O`` is treated by the controllers as an input; here
:func:`cuff_interaction_torque` maps the cuff forces measured by the TIFS sensors to joint torques.

Also here, because the control side may not import the device model: Table 2 ranges of motion and
the drive-train numbers of sec. 2.3, from which the MuJoCo model and the controllers both read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

GRAVITY_M_S2 = 9.81

# Table 2 (ranges of motion), Table 1 (RAUPEX max angle column) [deg].
SHOULDER_FLEXION_RANGE_DEG: tuple[float, float] = (-30.0, 135.0)
ELBOW_FLEXION_RANGE_DEG: tuple[float, float] = (0.0, 135.0)
SHOULDER_ABDUCTION_RANGE_DEG: tuple[float, float] = (-5.0, 90.0)
WRIST_RANGE_DEG: tuple[float, float] = (-45.0, 45.0)
ACTUATED_RANGE_DEG: tuple[tuple[float, float], tuple[float, float]] = (
    SHOULDER_FLEXION_RANGE_DEG,
    ELBOW_FLEXION_RANGE_DEG,
)
ACTUATED_RANGE_RAD: tuple[tuple[float, float], tuple[float, float]] = tuple(  # type: ignore[assignment]
    (math.radians(lo), math.radians(hi)) for lo, hi in ACTUATED_RANGE_DEG
)

# Drive train, sec. 2.3: Motori (MAE) M542 brushless DC motor, 0.64 Nm continuous, 40:1 harmonic
# drive, 1.75 cable-pulley stage: 0.64 * 40 * 1.75 = 44.8 Nm at the shoulder (Table 1).
MOTOR_CONTINUOUS_TORQUE_NM = 0.64
HARMONIC_DRIVE_RATIO = 40.0
SHOULDER_CABLE_RATIO = 1.75
# Table 1 lists 32.5 Nm at the elbow with the same motor and harmonic drive. The paper gives only
# one cable ratio (1.75, stated for the shoulder); the elbow figure is reproduced if its pulley
# stage is 32.5 / 25.6 = 1.27. That inference is used here (it sets the reflected rotor inertia);
# the alternative reading (same 1.75 stage, 32.5 Nm as a driver current limit) is noted in
# assets/raupex/README.md.
ELBOW_CABLE_RATIO = 32.5 / (MOTOR_CONTINUOUS_TORQUE_NM * HARMONIC_DRIVE_RATIO)
JOINT_GEAR_RATIO: tuple[float, float] = (
    HARMONIC_DRIVE_RATIO * SHOULDER_CABLE_RATIO,
    HARMONIC_DRIVE_RATIO * ELBOW_CABLE_RATIO,
)
JOINT_TORQUE_LIMIT_NM: tuple[float, float] = tuple(  # type: ignore[assignment]
    MOTOR_CONTINUOUS_TORQUE_NM * n for n in JOINT_GEAR_RATIO
)


class RaupexDynamicsError(ValueError):
    """A dynamics parameter or argument is outside its physically meaningful range."""


def _finite_nonneg(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise RaupexDynamicsError(f"{name} must be finite and >= 0, got {value}")


def _vec2(name: str, value: ArrayLike) -> FloatArray:
    if isinstance(value, np.ndarray) and value.shape == (2,) and value.dtype == np.float64:
        return value  # hot path: called several times per control tick
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,):
        raise RaupexDynamicsError(f"{name} must have shape (2,), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class MassProps:
    """Mass properties of one rigid part moving with a link.

    Attributes:
        mass_kg: [kg], >= 0.
        com_m: distance of the CoM from the link's proximal joint along the link axis [m].
        inertia_kgm2: moment of inertia about the CoM, about an axis parallel to the joint axes
            [kg m^2], >= 0.
    """

    mass_kg: float
    com_m: float
    inertia_kgm2: float

    def __post_init__(self) -> None:
        _finite_nonneg("mass_kg", self.mass_kg)
        _finite_nonneg("inertia_kgm2", self.inertia_kgm2)
        if not math.isfinite(self.com_m):
            raise RaupexDynamicsError(f"com_m must be finite, got {self.com_m}")


def combine(*parts: MassProps) -> MassProps:
    """Lump rigidly joined parts of one link into one body.

    The paper writes m_1 = m_O1 + m_R1 and I_1 = I_O1 + I_R1 with a single l_C1; that sum is only
    exact when both CoMs coincide. Here the combined CoM is the mass-weighted mean and the
    combined inertia about it follows the parallel-axis theorem, which is exact for parts whose
    CoMs lie on the link axis.
    """
    if not parts:
        raise RaupexDynamicsError("combine needs at least one part")
    mass = sum(p.mass_kg for p in parts)
    if mass <= 0.0:
        raise RaupexDynamicsError("combined mass must be > 0")
    com = sum(p.mass_kg * p.com_m for p in parts) / mass
    inertia = sum(p.inertia_kgm2 + p.mass_kg * (p.com_m - com) ** 2 for p in parts)
    return MassProps(mass_kg=mass, com_m=com, inertia_kgm2=inertia)


@dataclass(frozen=True)
class ChainParams:
    """Parameters of the 2-link chain of eq. 2-4.

    Attributes:
        l1_m: shoulder-to-elbow axis distance l_1 [m], > 0.
        link1: upper-arm link (m_1, l_C1, I_1).
        link2: forearm link incl. handle / hand (m_2, l_C2, I_2), CoM measured from the elbow.
        gravity_m_s2: g [m/s^2], >= 0.
        rotor_inertia_kgm2: motor + gear input inertia reflected to each joint, J_m N^2
            [kg m^2], shape (2,). Not in eq. 2 of the paper; it adds to the diagonal of M
            because each motor turns with its own joint's relative angle. Zero reproduces eq. 2.
    """

    l1_m: float
    link1: MassProps
    link2: MassProps
    gravity_m_s2: float = GRAVITY_M_S2
    rotor_inertia_kgm2: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.l1_m) and self.l1_m > 0.0):
            raise RaupexDynamicsError(f"l1_m must be finite and > 0, got {self.l1_m}")
        _finite_nonneg("gravity_m_s2", self.gravity_m_s2)
        if len(self.rotor_inertia_kgm2) != 2:
            raise RaupexDynamicsError("rotor_inertia_kgm2 must have 2 entries")
        for k, j in enumerate(self.rotor_inertia_kgm2):
            _finite_nonneg(f"rotor_inertia_kgm2[{k}]", j)


def mass_matrix(theta: ArrayLike, p: ChainParams) -> FloatArray:
    """Inertia matrix M(theta) of eq. 2 [kg m^2], shape (2, 2), symmetric positive definite.

    Correct terms (standard planar 2R derivation from the kinetic energy)::

        M_11 = m1 lC1^2 + m2 (l1^2 + lC2^2 + 2 l1 lC2 cos th2) + I1 + I2
        M_12 = M_21 = m2 (lC2^2 + l1 lC2 cos th2) + I2
        M_22 = m2 lC2^2 + I2

    Typos in the paper's eq. 2: (a) the M_21 line ends in a garbled symbol ("Q_2") where J_2
    belongs, so M_21 must equal M_12 (M is symmetric); (b) the last line is labelled M_12 a second
    time although it is the M_22 entry (m2 lC2^2 + J2), which gives two contradictory M_12 values
    and no M_22; (c) the equation writes J_1, J_2 while the text defines the same quantities as
    I_1, I_2 (inertias about the link CoMs). Implemented: the terms above, plus the optional
    reflected rotor inertia on the diagonal (:class:`ChainParams`).

    Args:
        theta: joint angles (shoulder, elbow) [rad], shape (2,).
    """
    th = _vec2("theta", theta)
    m1, lc1, i1 = p.link1.mass_kg, p.link1.com_m, p.link1.inertia_kgm2
    m2, lc2, i2 = p.link2.mass_kg, p.link2.com_m, p.link2.inertia_kgm2
    l1 = p.l1_m
    c2 = math.cos(th[1])
    m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2.0 * l1 * lc2 * c2) + i1 + i2
    m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    m22 = m2 * lc2**2 + i2
    return np.array(
        [
            [m11 + p.rotor_inertia_kgm2[0], m12],
            [m12, m22 + p.rotor_inertia_kgm2[1]],
        ]
    )


def coriolis_matrix(theta: ArrayLike, dtheta: ArrayLike, p: ChainParams) -> FloatArray:
    """Coriolis/centrifugal matrix C(theta, dtheta) of eq. 3 [N m s/rad], shape (2, 2).

    With h = -m2 l1 lC2 sin th2: C_11 = h dth2, C_12 = h (dth1 + dth2), C_21 = -h dth1, C_22 = 0,
    as printed in the paper (these entries are correct; eq. 1 multiplies C by dtheta, so the paper's
    "C in R^2" means the product, not the matrix). This choice makes dM/dt - 2C skew-symmetric.

    Args:
        theta: [rad], shape (2,). dtheta: [rad/s], shape (2,).
    """
    th = _vec2("theta", theta)
    dth = _vec2("dtheta", dtheta)
    h = -p.link2.mass_kg * p.l1_m * p.link2.com_m * math.sin(th[1])
    return np.array([[h * dth[1], h * (dth[0] + dth[1])], [-h * dth[0], 0.0]])


def gravity_torque(theta: ArrayLike, p: ChainParams) -> FloatArray:
    """Gravity torque G(theta) = (g_1, g_2) of eq. 4 [N m], shape (2,).

    g_1 = (m1 lC1 + m2 l1) g sin th1 + m2 g lC2 sin(th1 + th2);  g_2 = m2 g lC2 sin(th1 + th2).
    These are the torques the actuators must supply to hold the chain still, i.e. the gravity
    compensation terms of the passive mode (sec. 3.3).

    Args:
        theta: [rad], shape (2,).
    """
    th = _vec2("theta", theta)
    g = p.gravity_m_s2
    m1, lc1 = p.link1.mass_kg, p.link1.com_m
    m2, lc2 = p.link2.mass_kg, p.link2.com_m
    s12 = math.sin(th[0] + th[1])
    g2 = m2 * g * lc2 * s12
    g1 = (m1 * lc1 + m2 * p.l1_m) * g * math.sin(th[0]) + g2
    return np.array([g1, g2])


def inverse_dynamics(
    theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike, p: ChainParams
) -> FloatArray:
    """Left-hand side of eq. 1, M ddtheta + C dtheta + G [N m], shape (2,).

    Args:
        theta: [rad], dtheta: [rad/s], ddtheta: [rad/s^2], each shape (2,).
    """
    dth = _vec2("dtheta", dtheta)
    return (
        mass_matrix(theta, p) @ _vec2("ddtheta", ddtheta)
        + coriolis_matrix(theta, dth, p) @ dth
        + gravity_torque(theta, p)
    )


def forward_dynamics(
    theta: ArrayLike, dtheta: ArrayLike, torque: ArrayLike, p: ChainParams
) -> FloatArray:
    """Joint accelerations from eq. 1 for the net torque tau - tau_F - tau_O [rad/s^2], shape (2,).

    Args:
        theta: [rad], dtheta: [rad/s], torque: net joint torque [N m], each shape (2,).
    """
    dth = _vec2("dtheta", dtheta)
    rhs = _vec2("torque", torque) - coriolis_matrix(theta, dth, p) @ dth - gravity_torque(theta, p)
    # numpy's hints give solve a generic floating result; of float64 operands it is float64.
    return cast(FloatArray, np.linalg.solve(mass_matrix(theta, p), rhs))


@dataclass(frozen=True)
class FrictionParams:
    """Joint friction of eq. 5, per joint (shoulder, elbow).

    Attributes:
        viscous_robot_nms: D_R [N m s/rad], shape (2,).
        coulomb_robot_nm: C_R [N m], shape (2,).
        viscous_operator_nms: D_O [N m s/rad], shape (2,). The paper writes D_O(u(t)) without
            defining u; a constant per joint is used (the operator's passive joint damping).
        smoothing_velocity_rad_s: v_s [rad/s], > 0 for compensation: sign(v) is replaced by
            tanh(v / v_s) because a discontinuous sign on a noisy velocity chatters at rest;
            0 gives the exact sign of eq. 5.
    """

    viscous_robot_nms: tuple[float, float] = (0.0, 0.0)
    coulomb_robot_nm: tuple[float, float] = (0.0, 0.0)
    viscous_operator_nms: tuple[float, float] = (0.0, 0.0)
    smoothing_velocity_rad_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("viscous_robot_nms", "coulomb_robot_nm", "viscous_operator_nms"):
            vals = getattr(self, name)
            if len(vals) != 2:
                raise RaupexDynamicsError(f"{name} must have 2 entries, got {len(vals)}")
            for k, v in enumerate(vals):
                _finite_nonneg(f"{name}[{k}]", v)
        _finite_nonneg("smoothing_velocity_rad_s", self.smoothing_velocity_rad_s)


def friction_torque(dtheta: ArrayLike, f: FrictionParams) -> FloatArray:
    """Friction torque tau_F of eq. 5 [N m], shape (2,).

    tau_F = D_R dtheta + C_R sign(dtheta) + D_O dtheta, with the smoothed sign described in
    :class:`FrictionParams`.

    Args:
        dtheta: joint velocities [rad/s], shape (2,).
    """
    v = _vec2("dtheta", dtheta)
    if f.smoothing_velocity_rad_s > 0.0:
        sgn = np.tanh(v / f.smoothing_velocity_rad_s)
    else:
        sgn = np.sign(v)
    return (
        np.asarray(f.viscous_robot_nms) * v
        + np.asarray(f.coulomb_robot_nm) * sgn
        + np.asarray(f.viscous_operator_nms) * v
    )


def gravity_torque_pair(t1: float, t2: float, p: ChainParams) -> tuple[float, float]:
    """:func:`gravity_torque` (eq. 4) for scalar angles [rad] -> (g_1, g_2) [N m].

    The per-tick controllers work on two joints, where numpy's per-call overhead costs more
    than the arithmetic; the array functions stay the reference (and are what tests check).
    """
    g = p.gravity_m_s2
    m2, lc2 = p.link2.mass_kg, p.link2.com_m
    g2 = m2 * g * lc2 * math.sin(t1 + t2)
    return (p.link1.mass_kg * p.link1.com_m + m2 * p.l1_m) * g * math.sin(t1) + g2, g2


def friction_torque_pair(v1: float, v2: float, f: FrictionParams) -> tuple[float, float]:
    """:func:`friction_torque` (eq. 5) for scalar rates [rad/s] -> [N m]."""
    vs = f.smoothing_velocity_rad_s
    out = []
    for k, v in enumerate((v1, v2)):
        sgn = math.tanh(v / vs) if vs > 0.0 else (0.0 if v == 0.0 else math.copysign(1.0, v))
        viscous = f.viscous_robot_nms[k] + f.viscous_operator_nms[k]
        out.append(viscous * v + f.coulomb_robot_nm[k] * sgn)
    return out[0], out[1]


@dataclass(frozen=True)
class CuffGeometry:
    """Where the TIFS cuffs sit on the robot links.

    Attributes:
        l1_m: robot shoulder-to-elbow distance [m], > 0.
        upper_cuff_m: upper-arm cuff centre from the shoulder axis [m], > 0.
        fore_cuff_m: forearm cuff centre from the elbow axis [m], > 0.
    """

    l1_m: float
    upper_cuff_m: float
    fore_cuff_m: float

    def __post_init__(self) -> None:
        for name in ("l1_m", "upper_cuff_m", "fore_cuff_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise RaupexDynamicsError(f"{name} must be finite and > 0, got {v}")


def cuff_interaction_torque(
    theta: ArrayLike, cuff_force_n: ArrayLike, cuff: CuffGeometry
) -> FloatArray:
    """Joint torques tau_O = J_c^T f_O of the forces the operator applies at the cuffs [N m], (2,).

    Sec. 3.3 assumes the interaction forces concentrate at the two connections. Each cuff force is
    2-D in the flexion plane, in the frame of the robot link it sits on: ``normal`` along the
    direction the cuff moves under positive flexion of that link, ``axial`` distally along the
    link. With e_1, e_2 the unit link directions (e_1 x e_2 = sin th2, e_1 x n_2 = cos th2)::

        tau_1 = r1 f1n + (r2 + l1 cos th2) f2n + l1 sin th2 f2a
        tau_2 = r2 f2n

    The upper-arm cuff's axial force passes through the shoulder axis and produces no torque.

    Args:
        theta: robot joint angles [rad], shape (2,).
        cuff_force_n: force of the operator on the robot [N], shape (2, 2): rows (upper-arm cuff,
            forearm cuff), columns (normal, axial).
    """
    th = _vec2("theta", theta)
    f = np.asarray(cuff_force_n, dtype=np.float64)
    if f.shape != (2, 2):
        raise RaupexDynamicsError(f"cuff_force_n must have shape (2, 2), got {f.shape}")
    r1, r2, l1 = cuff.upper_cuff_m, cuff.fore_cuff_m, cuff.l1_m
    tau2 = r2 * f[1, 0]
    tau1 = r1 * f[0, 0] + (r2 + l1 * math.cos(th[1])) * f[1, 0] + l1 * math.sin(th[1]) * f[1, 1]
    return np.array([tau1, tau2])


def cuff_interaction_torque_pair(
    t2: float, f_upper_normal: float, f_fore_normal: float, f_fore_axial: float, cuff: CuffGeometry
) -> tuple[float, float]:
    """:func:`cuff_interaction_torque` for scalars: elbow angle [rad], cuff forces [N] -> [N m]."""
    r1, r2, l1 = cuff.upper_cuff_m, cuff.fore_cuff_m, cuff.l1_m
    tau1 = r1 * f_upper_normal + (r2 + l1 * math.cos(t2)) * f_fore_normal
    return tau1 + l1 * math.sin(t2) * f_fore_axial, r2 * f_fore_normal


def cuff_joint_stiffness(
    t2: float, cuff: CuffGeometry, stiffness_n_m: float
) -> tuple[float, float, float]:
    """Joint-space stiffness K_c = k J_c^T J_c of the two cuffs, (K11, K12, K22) [N m/rad].

    The cuffs are isotropic springs of stiffness ``stiffness_n_m`` [N/m] between matching sites
    on the robot and the wearer; J_c is the Jacobian of :func:`cuff_interaction_torque` (rows:
    upper-arm normal, forearm normal, forearm axial), so that a small operator-robot deviation
    Delta theta [rad] loads the robot with K_c Delta theta::

        K11 = k (r1^2 + r2^2 + l1^2 + 2 r2 l1 cos th2),  K12 = k r2 (r2 + l1 cos th2),
        K22 = k r2^2

    Args:
        t2: elbow angle [rad].
        cuff: where the cuffs sit.
        stiffness_n_m: each cuff's spring stiffness [N/m], > 0.
    """
    r1, r2, l1 = cuff.upper_cuff_m, cuff.fore_cuff_m, cuff.l1_m
    k, c = stiffness_n_m, math.cos(t2)
    return (
        k * (r1 * r1 + r2 * r2 + l1 * l1 + 2.0 * r2 * l1 * c),
        k * r2 * (r2 + l1 * c),
        k * r2 * r2,
    )


def static_cuff_deviation(
    gravity_nm: tuple[float, float],
    cuff_stiffness: tuple[float, float, float],
    holding_stiffness: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float]:
    """Deviation Delta theta = theta_O - theta_R of an arm at rest in its cuffs [rad].

    Solves (K_c + H) Delta theta = -G_O: the arm's weight G_O [N m] deflects the cuffs, of
    joint-space stiffness K_c = (K11, K12, K22) [N m/rad] (:func:`cuff_joint_stiffness`), against
    whatever else holds the deviation, the diagonal H = (H1, H2) [N m/rad]:

    * a robot holding its posture with a relaxed arm in the cuffs (active mode, no voluntary
      torque): H = 0, the cuffs carry the whole arm;
    * the passive mode's impedance law, whatever the wearer does: H = k_p / (1 - k_p) K
      (statics in :mod:`sim.control.raupex_impedance`).

    Args:
        gravity_nm: the arm's gravity torque (g1, g2) of eq. 4 (operator's share) [N m].
        cuff_stiffness: (K11, K12, K22) [N m/rad], positive definite.
        holding_stiffness: (H1, H2) [N m/rad], >= 0.
    """
    a11 = cuff_stiffness[0] + holding_stiffness[0]
    a12 = cuff_stiffness[1]
    a22 = cuff_stiffness[2] + holding_stiffness[1]
    det = a11 * a22 - a12 * a12
    if not (det > 0.0 and a11 > 0.0):
        raise RaupexDynamicsError(f"K_c + H must be positive definite, got det {det}")
    g1, g2 = gravity_nm
    return (-(a22 * g1 - a12 * g2) / det, -(a11 * g2 - a12 * g1) / det)


def cuff_force_from_torque(
    theta: ArrayLike, torque_nm: ArrayLike, cuff: CuffGeometry
) -> FloatArray:
    """Normal cuff forces that produce ``torque_nm`` through :func:`cuff_interaction_torque` [N].

    With the axial components set to zero the map is square and always invertible (r1, r2 > 0)::

        f2n = tau_2 / r2,   f1n = (tau_1 - (r2 + l1 cos th2) f2n) / r1

    Args:
        theta: robot joint angles [rad], shape (2,).
        torque_nm: joint torques [N m], shape (2,).

    Returns:
        shape (2, 2), rows (upper-arm cuff, forearm cuff), columns (normal, axial = 0).
    """
    th = _vec2("theta", theta)
    tau = _vec2("torque_nm", torque_nm)
    r1, r2, l1 = cuff.upper_cuff_m, cuff.fore_cuff_m, cuff.l1_m
    f2n = tau[1] / r2
    f1n = (tau[0] - (r2 + l1 * math.cos(th[1])) * f2n) / r1
    return np.array([[f1n, 0.0], [f2n, 0.0]])


def quasi_interaction_force(
    cuff_force_n: ArrayLike,
    theta: ArrayLike,
    chain: ChainParams,
    robot_chain: ChainParams,
    cuff: CuffGeometry,
    dtheta: ArrayLike = (0.0, 0.0),
    ddtheta: ArrayLike = (0.0, 0.0),
) -> FloatArray:
    """Quasi-interaction cuff forces: the operator's active share of the cuff load [N], (2, 2).

    Eq. 1 is written for the combined operator + robot system (m_1 = m_O1 + m_R1, ...), so the
    tau_O in it is what the operator's muscles add: the weight and inertia of the arm are already
    in M, C, G. A cuff, however, also carries the arm's passive load; for an arm moving with the
    robot that load is tau_O,passive = -(M_O ddtheta + C_O dtheta + G_O), the operator's share of
    eq. 1, obtained exactly as the difference of the combined and the robot-only inverse dynamics
    (M, C and G are linear in the masses, first and second mass moments). Removing it here keeps
    the compensation (eq. 4, combined) and the force loop from counting the arm twice, and keeps
    the mode trigger from reading the load of a relaxed arm as effort. The paper's TIFS signal is
    likewise "not the entire force ... but the representative change in the interaction force"
    (sec. 3.1). With the default zero rates only the static load (G_O) is removed.

    The subtraction is done on torques, tau_q = J_c^T f + (ID_chain - ID_robot)(theta, dtheta,
    ddtheta), and returned as the equivalent normal cuff forces (:func:`cuff_force_from_torque`,
    axial columns zero): how the load splits between the cuffs and between their normal and axial
    directions depends on soft tissue and joint alignment and is not observable, the torque is.
    So J_c^T f_q = tau_q exactly.

    Args:
        cuff_force_n: measured cuff forces of the operator on the robot [N], shape (2, 2).
        theta: robot joint angles [rad], shape (2,) (the wearer's are close to them).
        chain: combined operator + robot chain; robot_chain: the same robot alone.
        dtheta: robot joint rates [rad/s], shape (2,).
        ddtheta: robot joint accelerations [rad/s^2], shape (2,).
    """
    f = np.asarray(cuff_force_n, dtype=np.float64)
    if f.shape != (2, 2):
        raise RaupexDynamicsError(f"cuff_force_n must have shape (2, 2), got {f.shape}")
    th = _vec2("theta", theta)
    dth = _vec2("dtheta", dtheta)
    ddth = _vec2("ddtheta", ddtheta)
    # Scalar arithmetic: this runs every control tick on 2-vectors, where numpy's per-call
    # overhead would dominate. Same expressions as inverse_dynamics / cuff_interaction_torque /
    # cuff_force_from_torque.
    t1, t2 = float(th[0]), float(th[1])
    v1, v2, a1, a2 = float(dth[0]), float(dth[1]), float(ddth[0]), float(ddth[1])
    c1, c2 = _inverse_dynamics_scalar(t1, t2, v1, v2, a1, a2, chain)
    r1_, r2_ = _inverse_dynamics_scalar(t1, t2, v1, v2, a1, a2, robot_chain)
    r1, r2, l1 = cuff.upper_cuff_m, cuff.fore_cuff_m, cuff.l1_m
    cos2, sin2 = math.cos(t2), math.sin(t2)
    f1n, f2n, f2a = float(f[0, 0]), float(f[1, 0]), float(f[1, 1])
    tau1 = r1 * f1n + (r2 + l1 * cos2) * f2n + l1 * sin2 * f2a + c1 - r1_
    tau2 = r2 * f2n + c2 - r2_
    q2 = tau2 / r2
    q1 = (tau1 - (r2 + l1 * cos2) * q2) / r1
    return np.array([[q1, 0.0], [q2, 0.0]])


def _inverse_dynamics_scalar(
    t1: float, t2: float, v1: float, v2: float, a1: float, a2: float, p: ChainParams
) -> tuple[float, float]:
    """:func:`inverse_dynamics` in scalars (eq. 2-4 with the rotor inertia) [N m]."""
    m1, lc1, i1 = p.link1.mass_kg, p.link1.com_m, p.link1.inertia_kgm2
    m2, lc2, i2 = p.link2.mass_kg, p.link2.com_m, p.link2.inertia_kgm2
    l1, g = p.l1_m, p.gravity_m_s2
    c2 = math.cos(t2)
    m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2.0 * l1 * lc2 * c2) + i1 + i2
    m11 += p.rotor_inertia_kgm2[0]
    m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    m22 = m2 * lc2**2 + i2 + p.rotor_inertia_kgm2[1]
    h = -m2 * l1 * lc2 * math.sin(t2)
    g2 = m2 * g * lc2 * math.sin(t1 + t2)
    g1 = (m1 * lc1 + m2 * l1) * g * math.sin(t1) + g2
    return (
        m11 * a1 + m12 * a2 + h * v2 * v1 + h * (v1 + v2) * v2 + g1,
        m12 * a1 + m22 * a2 - h * v1 * v1 + g2,
    )


def joint_angles_from_segments(segment_angle_rad: ArrayLike) -> FloatArray:
    """Operator joint angles theta_O from inclinometer segment angles [rad], shape (2,).

    The inclinometers (sec. 3.1) measure each segment's inclination from the vertical in the
    flexion plane: phi_1 = theta_O1 (upper arm), phi_2 = theta_O1 + theta_O2 (forearm).
    """
    phi = _vec2("segment_angle_rad", segment_angle_rad)
    return np.array([phi[0], phi[1] - phi[0]])


def segment_angles_from_joints(theta_rad: ArrayLike) -> FloatArray:
    """Inverse of :func:`joint_angles_from_segments` [rad], shape (2,)."""
    th = _vec2("theta_rad", theta_rad)
    return np.array([th[0], th[0] + th[1]])
