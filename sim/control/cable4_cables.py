"""Cable routing, cable lengths, the cable Jacobian and force closure (paper 002, eq. 5-6).

The paper routes four cables from the shoulder cuff (fixed to the base frame) through Bowden
tubes to the upper-arm cuff (3-DOF shoulder module) and two cables, in Bowden tubes from the
base to the upper-arm cuff, on to the forearm cuff (1-DOF elbow module), but gives no anchor
coordinates. The routing here is a design of this project (assets/cable4/README.md, with a
figure); every cable is the straight free span between a Bowden-tube exit and a cuff anchor.

Lengths are free spans [m]: the sheath of each Bowden tube has fixed length and both ends
fixed, so the motor-side length differs from the free span by a constant. For the elbow cables
that is what decouples the modules: their exits ride on the upper arm, so their lengths depend
on q4 only.

Sign convention (be explicit, eq. 5-6): ``J = dl/dq`` (6, 4), so ``ldot = J qdot``. A cable
pulls its distal anchor towards its exit, so tensions f >= 0 [N] put the joint torque
``tau_cables = -J^T f`` on the arm. With tau the torque the cables must deliver, eq. 5-6 read
``J_s^T f_s + tau_s = 0`` and ``J_e^T f_e + tau_e = 0``, exactly as printed. The paper's
``[u_i; r_i x u_i]`` is the wrench one unit of tension puts on the cuff, with u_i the unit vector
from the cuff anchor towards the exit and r_i the anchor relative to the module's centre of
rotation; ``moment_structure_matrix`` returns its moment rows, and ``tau = -J^T f`` is that
moment mapped through the joint axes. ``cuff_jacobian`` is the same statics with the cuff's
rotation vector as coordinates, which stays full rank where Table I's shoulder does not (q2 = 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.control.cable4_kinematics import (
    N_JOINTS,
    ArmDynamics,
    ArmLoadModel,
    ChainFrames,
    DHParameters,
    chain_frames,
    cross3,
    forward_kinematics,
    joint_axes,
)
from sim.control.cable4_tension import (
    F_MAX_N,
    F_MIN_N,
    TensionSolver,
    cofactor_null_vector,
    gram_of_rows,
)

BodyName = Literal["base", "upper_arm", "forearm"]
BODIES: tuple[BodyName, ...] = ("base", "upper_arm", "forearm")
_BODY_FRAME: dict[str, int | None] = {"base": None, "upper_arm": 3, "forearm": 4}
"""DH frame each body's coordinates are given in (None: frame 0)."""

N_CABLES = 6
SHOULDER_CABLES = slice(0, 4)
ELBOW_CABLES = slice(4, 6)
SHOULDER_JOINTS = slice(0, 3)
ELBOW_JOINTS = slice(3, 4)

CABLE_NAMES: tuple[str, ...] = (
    "shoulder_1",
    "shoulder_2",
    "shoulder_3",
    "shoulder_4",
    "elbow_flexor",
    "elbow_extensor",
)
"""Cable order everywhere (tensions, lengths, Jacobian rows, actuators)."""


class RoutingError(ValueError):
    """A cable routing that the model cannot describe."""


@dataclass(frozen=True)
class Cable:
    """One cable's free span.

    Attributes:
        name: identifier, one of CABLE_NAMES.
        exit_body: body carrying the Bowden-tube exit, "base" or "upper_arm".
        exit_m: exit point in that body's frame [m], (3,).
        anchor_body: body carrying the cuff anchor, "upper_arm" or "forearm".
        anchor_m: anchor point in that body's frame [m], (3,).
    """

    name: str
    exit_body: BodyName
    exit_m: tuple[float, float, float]
    anchor_body: BodyName
    anchor_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        for fld in ("exit_body", "anchor_body"):
            if getattr(self, fld) not in BODIES:
                raise RoutingError(f"{fld} must be one of {BODIES}, got {getattr(self, fld)!r}")
        for fld in ("exit_m", "anchor_m"):
            v = getattr(self, fld)
            if len(v) != 3 or not all(math.isfinite(x) and abs(x) < 1.0 for x in v):
                raise RoutingError(f"{fld} must be 3 finite coordinates within 1 m, got {v}")


@dataclass(frozen=True)
class RoutingDesign:
    """Geometric parameters of the routing (sources and reasoning in assets/cable4/README.md).

    Frame 0: x down, y forward, z lateral (sim/control/cable4_kinematics.py). Exits of the
    shoulder cables are points on the shoulder cuff given in spherical form around the
    gleno-humeral centre; the upper-arm cuff anchors lie on a ring around x_3.

    Attributes:
        exit_radius_m: distance of the four shoulder exits from the shoulder centre [m].
        exit_polar_deg: angle of each exit from the upward vertical (-x_0) [deg], (4,).
        exit_azimuth_deg: azimuth of each exit about x_0 from +y_0 (forward) towards +z_0
            (lateral) [deg], (4,).
        cuff_fraction: upper-arm cuff position along the upper arm as a fraction of l_1.
        cuff_radius_m: radius of the upper-arm cuff anchor ring [m].
        cuff_azimuth_deg: azimuth of each anchor about x_3 from +y_3 towards +z_3 [deg], (4,).
        flexor_exit_back_m: flexor exit, distance proximal of the elbow along -x_3 [m].
        flexor_exit_standoff_m: its offset from the upper-arm axis, on the flexion side -z_3 [m].
        flexor_anchor_m: flexor anchor, distance distal of the elbow along x_4 [m].
        flexor_anchor_standoff_m: its offset from the forearm axis, flexion side +y_4 [m].
        extensor_exit_back_m: extensor exit, distance proximal of the elbow [m] (0: a posterior
            bracket level with the elbow, like an olecranon).
        extensor_exit_standoff_m: its offset from the upper-arm axis, on +z_3 [m].
        extensor_anchor_m: extensor anchor, distance distal of the elbow [m].
        extensor_anchor_standoff_m: its offset from the forearm axis, on -y_4 [m].
    """

    exit_radius_m: float = 0.35
    exit_polar_deg: tuple[float, float, float, float] = (50.0, 95.0, 110.0, 50.0)
    exit_azimuth_deg: tuple[float, float, float, float] = (5.0, 130.0, 170.0, 290.0)
    cuff_fraction: float = 0.90
    cuff_radius_m: float = 0.10
    cuff_azimuth_deg: tuple[float, float, float, float] = (40.0, 40.0, 255.0, 265.0)
    flexor_exit_back_m: float = 0.10
    flexor_exit_standoff_m: float = 0.07
    flexor_anchor_m: float = 0.10
    flexor_anchor_standoff_m: float = 0.07
    extensor_exit_back_m: float = 0.0
    extensor_exit_standoff_m: float = 0.08
    extensor_anchor_m: float = 0.04
    extensor_anchor_standoff_m: float = 0.08

    def __post_init__(self) -> None:
        checks = (
            ("exit_radius_m", self.exit_radius_m, 0.05, 0.5),
            ("cuff_fraction", self.cuff_fraction, 0.2, 0.95),
            ("cuff_radius_m", self.cuff_radius_m, 0.02, 0.15),
            ("flexor_exit_back_m", self.flexor_exit_back_m, 0.0, 0.2),
            ("flexor_exit_standoff_m", self.flexor_exit_standoff_m, 0.02, 0.15),
            ("flexor_anchor_m", self.flexor_anchor_m, 0.01, 0.2),
            ("flexor_anchor_standoff_m", self.flexor_anchor_standoff_m, 0.02, 0.15),
            ("extensor_exit_back_m", self.extensor_exit_back_m, 0.0, 0.2),
            ("extensor_exit_standoff_m", self.extensor_exit_standoff_m, 0.02, 0.15),
            ("extensor_anchor_m", self.extensor_anchor_m, 0.01, 0.2),
            ("extensor_anchor_standoff_m", self.extensor_anchor_standoff_m, 0.02, 0.15),
        )
        for name, v, lo, hi in checks:
            if not (math.isfinite(v) and lo <= v <= hi):
                raise RoutingError(f"{name} must be within {lo}..{hi}, got {v}")
        for name in ("exit_polar_deg", "exit_azimuth_deg", "cuff_azimuth_deg"):
            v = getattr(self, name)
            if len(v) != 4 or not all(math.isfinite(x) for x in v):
                raise RoutingError(f"{name} must be 4 finite angles, got {v}")
        if not all(0.0 <= p <= 180.0 for p in self.exit_polar_deg):
            raise RoutingError(
                f"exit_polar_deg must be within 0..180 deg, got {self.exit_polar_deg}"
            )


@dataclass(frozen=True)
class CableRouting:
    """The six cables of one exoskeleton fitted to one wearer.

    Attributes:
        dh: Table I of the wearer (the anchors ride on its frames).
        cables: six cables in CABLE_NAMES order: four base -> upper arm, two upper arm -> forearm.
    """

    dh: DHParameters
    cables: tuple[Cable, ...]

    def __post_init__(self) -> None:
        names = tuple(c.name for c in self.cables)
        if names != CABLE_NAMES:
            raise RoutingError(f"cables must be named {CABLE_NAMES} in order, got {names}")
        for c in self.cables[SHOULDER_CABLES]:
            if (c.exit_body, c.anchor_body) != ("base", "upper_arm"):
                raise RoutingError(f"cable {c.name} must run base -> upper_arm")
        for c in self.cables[ELBOW_CABLES]:
            if (c.exit_body, c.anchor_body) != ("upper_arm", "forearm"):
                raise RoutingError(f"cable {c.name} must run upper_arm -> forearm")

    def exits_m(self) -> np.ndarray:
        """Exit points in their bodies' frames [m], (6, 3)."""
        return np.array([c.exit_m for c in self.cables])

    def anchors_m(self) -> np.ndarray:
        """Anchor points in their bodies' frames [m], (6, 3)."""
        return np.array([c.anchor_m for c in self.cables])


def default_routing(dh: DHParameters, design: RoutingDesign | None = None) -> CableRouting:
    """The project's routing for a wearer with Table I lengths ``dh``.

    Shoulder exits: points at ``exit_radius_m`` from the shoulder centre (the shoulder cuff is a
    rigid shell around the shoulder, fixed to the base). Upper-arm anchors: a ring of radius
    ``cuff_radius_m`` at ``cuff_fraction * l_1``. Elbow: the exits sit on brackets of the
    upper-arm cuff standing off the arm, so that the extensor's free span stays behind the
    elbow over Table II's 0..70 deg (its exit is a posterior bracket level with the elbow, its
    anchor a short lever on the forearm cuff); the flexor runs from the cuff region 10 cm up
    the arm, so it keeps its moment arm in flexion.
    """
    d = design or RoutingDesign()
    cables: list[Cable] = []
    cuff_x = d.cuff_fraction * dh.l1_m
    for k in range(4):
        pol = math.radians(d.exit_polar_deg[k])
        az = math.radians(d.exit_azimuth_deg[k])
        exit_m = (
            -d.exit_radius_m * math.cos(pol),
            d.exit_radius_m * math.sin(pol) * math.cos(az),
            d.exit_radius_m * math.sin(pol) * math.sin(az),
        )
        phi = math.radians(d.cuff_azimuth_deg[k])
        anchor_m = (cuff_x, d.cuff_radius_m * math.cos(phi), d.cuff_radius_m * math.sin(phi))
        cables.append(Cable(CABLE_NAMES[k], "base", _round(exit_m), "upper_arm", _round(anchor_m)))
    # Flexion (q4 > 0) swings x_4 towards -z_3; in frame 4 the flexion side is +y_4.
    cables.append(
        Cable(
            CABLE_NAMES[4],
            "upper_arm",
            _round((dh.l1_m - d.flexor_exit_back_m, 0.0, -d.flexor_exit_standoff_m)),
            "forearm",
            (d.flexor_anchor_m, d.flexor_anchor_standoff_m, 0.0),
        )
    )
    cables.append(
        Cable(
            CABLE_NAMES[5],
            "upper_arm",
            _round((dh.l1_m - d.extensor_exit_back_m, 0.0, d.extensor_exit_standoff_m)),
            "forearm",
            (d.extensor_anchor_m, -d.extensor_anchor_standoff_m, 0.0),
        )
    )
    return CableRouting(dh=dh, cables=tuple(cables))


def _round(v: tuple[float, float, float]) -> tuple[float, float, float]:
    # Rounded to 0.01 mm so that the MJCF text and this table hold the same numbers.
    return (round(v[0], 5) + 0.0, round(v[1], 5) + 0.0, round(v[2], 5) + 0.0)


# -- geometry -----------------------------------------------------------------------------------


def _to_base(points: np.ndarray, bodies: Sequence[str], frames: list[np.ndarray]) -> np.ndarray:
    out = np.empty_like(points)
    for i, (p, b) in enumerate(zip(points, bodies, strict=True)):
        k = _BODY_FRAME[b]
        out[i] = p if k is None else frames[k - 1][:3, :3] @ p + frames[k - 1][:3, 3]
    return out


def cable_points(
    q: Sequence[float] | np.ndarray, routing: CableRouting
) -> tuple[np.ndarray, np.ndarray]:
    """Exit and anchor points in frame 0 [m], each (6, 3), at joint angles ``q`` [rad]."""
    frames = forward_kinematics(q, routing.dh)
    exits = _to_base(routing.exits_m(), [c.exit_body for c in routing.cables], frames)
    anchors = _to_base(routing.anchors_m(), [c.anchor_body for c in routing.cables], frames)
    return exits, anchors


def cable_lengths(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """Free-span length of each cable [m], (6,), at joint angles ``q`` [rad] (4,)."""
    exits, anchors = cable_points(q, routing)
    return np.linalg.norm(anchors - exits, axis=1)


def cable_jacobian(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """``J = dl/dq`` [m/rad], (6, 4), analytic (eq. 5-6 use J^T; tau_cables = -J^T f).

    With u_i the unit vector from exit to anchor, ``dl_i/dt = u_i . (v_anchor - v_exit)`` and a
    point p of a body moved by joint j has ``dp/dq_j = z_j x (p - o_j)``. Joints that move both
    ends of a cable (q1..q3 for the elbow cables) contribute ``u . (z x (a - e)) = 0``
    exactly, since a - e is parallel to u, so they are skipped.
    """
    return cable_lengths_and_jacobian(q, routing)[1]


def cable_lengths_and_jacobian(
    q: Sequence[float] | np.ndarray, routing: CableRouting
) -> tuple[np.ndarray, np.ndarray]:
    """``(cable_lengths, cable_jacobian)`` from one forward-kinematics pass: (6,) [m], (6, 4)."""
    z, o, frames = joint_axes(q, routing.dh)
    exits = _to_base(routing.exits_m(), [c.exit_body for c in routing.cables], frames)
    anchors = _to_base(routing.anchors_m(), [c.anchor_body for c in routing.cables], frames)
    span = anchors - exits
    lengths = np.linalg.norm(span, axis=1)
    u = span / lengths[:, None]
    jac = np.zeros((N_CABLES, N_JOINTS))
    for i, c in enumerate(routing.cables):
        n_exit = _moving_joints(c.exit_body)
        n_anchor = _moving_joints(c.anchor_body)
        for j in range(n_exit, n_anchor):
            # u . (z x r) = z . (r x u); joints below n_exit move both ends and cancel.
            jac[i, j] = z[j] @ cross3(anchors[i] - o[j], u[i])
    return lengths, jac


def _moving_joints(body: str) -> int:
    """Number of leading joints that move ``body``."""
    k = _BODY_FRAME[body]
    return 0 if k is None else k


def moment_structure_matrix(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """Moment on the upper-arm cuff about the shoulder centre per unit tension, in frame 0.

    The lower block ``r_i x u_i`` of the paper's J^T (eq. 5-6) for the shoulder cables, with
    u_i from anchor towards exit (the pull) and r_i the anchor relative to the shoulder centre.
    Shape (3, 4) [m]. Independent of how the orientation is parametrised, so it is the matrix
    whose force closure is the mechanism's.
    """
    exits, anchors = cable_points(q, routing)
    pull = exits[SHOULDER_CABLES] - anchors[SHOULDER_CABLES]
    u = pull / np.linalg.norm(pull, axis=1, keepdims=True)
    return np.cross(anchors[SHOULDER_CABLES], u).T


@dataclass(frozen=True, eq=False)
class CableGeometry:
    """Everything the control law needs from the cables at one pose.

    Attributes:
        lengths_m: free spans l [m] (6,).
        jacobian: J = dl/dq [m/rad] (6, 4).
        cuff_jacobian: the shoulder cables' dl/dtheta [m/rad] (4, 3) (``cuff_jacobian``).
    """

    lengths_m: np.ndarray
    jacobian: np.ndarray
    cuff_jacobian: np.ndarray


def _rotate(r: Sequence[Sequence[float]], p: Sequence[float]) -> tuple[float, float, float]:
    """R p for a 3 x 3 rotation given as rows."""
    return (
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
    )


def _span_terms(
    lever: tuple[float, float, float], span: tuple[float, float, float]
) -> tuple[float, tuple[float, float, float]]:
    """(length [m], lever x u [m]) of a span with unit vector u = span / length."""
    sx, sy, sz = span
    length = math.sqrt(sx * sx + sy * sy + sz * sz)
    ux, uy, uz = sx / length, sy / length, sz / length
    lx, ly, lz = lever
    return length, (ly * uz - lz * uy, lz * ux - lx * uz, lx * uy - ly * ux)


class RoutingKinematics:
    """``cable_lengths_and_jacobian`` and ``cuff_jacobian`` in one pass (same numbers, tested).

    The routing's constant points (exit and anchor per body) are converted once; the pose
    enters as ``ChainFrames``, which the control loop shares with the arm dynamics. Relies on
    the structure that ``CableRouting`` enforces: shoulder cables base -> upper arm (frame 3),
    elbow cables upper arm -> forearm (frame 4). On Python floats: for six 3-vectors a numpy
    call per operation costs more than the arithmetic.

    Args:
        routing: cable routing of the fitted exoskeleton.
    """

    def __init__(self, routing: CableRouting) -> None:
        self.routing = routing
        exits, anchors = routing.exits_m().tolist(), routing.anchors_m().tolist()
        self._shoulder_exits = exits[SHOULDER_CABLES]  # frame 0
        self._shoulder_anchors = anchors[SHOULDER_CABLES]  # frame 3
        self._elbow_exits = exits[ELBOW_CABLES]  # frame 3
        self._elbow_anchors = anchors[ELBOW_CABLES]  # frame 4

    def evaluate(self, frames: ChainFrames) -> CableGeometry:
        """Lengths, J and the cuff Jacobian at the pose of ``frames``."""
        _, _, r3, r4 = frames.rotation_rows
        z1, z2, z3, z4 = frames.axis_rows
        ox, oy, oz = frames.elbow
        lengths = []
        jac = []
        cuff = []
        for exit_m, anchor_m in zip(self._shoulder_exits, self._shoulder_anchors, strict=True):
            a = _rotate(r3, anchor_m)
            span = (a[0] - exit_m[0], a[1] - exit_m[1], a[2] - exit_m[2])
            # Shoulder joints all pivot at the shoulder centre (frame 0's origin): dl_i/dq_j =
            # z_j . (a_i x u_i), and a_i x u_i is also the cuff Jacobian's row.
            length, (cx, cy, cz) = _span_terms(a, span)
            lengths.append(length)
            cuff.append((cx, cy, cz))
            jac.append(
                (
                    cx * z1[0] + cy * z1[1] + cz * z1[2],
                    cx * z2[0] + cy * z2[1] + cz * z2[2],
                    cx * z3[0] + cy * z3[1] + cz * z3[2],
                    0.0,
                )
            )
        for exit_m, anchor_m in zip(self._elbow_exits, self._elbow_anchors, strict=True):
            e = _rotate(r3, exit_m)
            lever = _rotate(r4, anchor_m)  # anchor relative to the elbow centre
            span = (ox + lever[0] - e[0], oy + lever[1] - e[1], oz + lever[2] - e[2])
            length, (cx, cy, cz) = _span_terms(lever, span)
            lengths.append(length)
            jac.append((0.0, 0.0, 0.0, cx * z4[0] + cy * z4[1] + cz * z4[2]))
        return CableGeometry(np.array(lengths), np.array(jac), np.array(cuff))


# -- force closure ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClosureResult:
    """Positive spanning test of a structure matrix A (n, m), m = n + 1.

    Attributes:
        closed: True if A has rank n and a strictly positive null-space vector.
        rank: numerical rank of A.
        null_vector: unit null-space vector with positive sum (m,), None if rank < n.
        balance: min/max of the null vector's entries (> 0 iff closed), in [-1, 1].
    """

    closed: bool
    rank: int
    null_vector: np.ndarray | None
    balance: float


def positive_spanning(a: np.ndarray, rtol: float = 1e-9) -> ClosureResult:
    """Force closure of m = n + 1 cables: A's columns positively span R^n.

    For a full-rank (n, n+1) matrix that holds iff its one-dimensional null space contains a
    strictly positive vector (then every torque direction is a positive combination, and the
    null vector is the pretension that leaves the torque unchanged).
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n, m = a.shape
    if m != n + 1:
        raise RoutingError(f"structure matrix must be (n, n+1), got {a.shape}")
    _, s_full, vt = np.linalg.svd(a)  # one decomposition: singular values and null vector
    rank = int(np.sum(s_full > rtol * max(s_full[0], 1e-300)))
    if rank < n:
        return ClosureResult(False, rank, None, -1.0)
    v = vt[-1]
    if v.sum() < 0.0:
        v = -v
    balance = float(v.min() / v.max())
    return ClosureResult(bool(v.min() > 0.0), rank, v, balance)


_CLOSURE_GRAM_FLOOR = 1e-4
"""``shoulder_closure`` trusts the cofactor null vector only if lambda_min(G) >= this * trace(G)
(G = A A^T): rank 3 beyond doubt (``positive_spanning`` asks sigma_min > 1e-9 sigma_max) and
the vector accurate to about 1e-12. Inside Table II the bound is typically 0.05."""


def shoulder_closure(cuff_rows: Sequence[Sequence[float]]) -> ClosureResult:
    """``positive_spanning(-cuff^T)`` for the four shoulder cables, from the cofactors.

    The null vector of a well-conditioned 3 x 4 matrix in closed form, on Python floats, where
    the SVD costs several numpy calls; anything near rank-deficient goes to
    ``positive_spanning`` itself (the reference form, tested against it).

    Args:
        cuff_rows: the cuff Jacobian [m/rad] as four rows of three floats.
    """
    gxx, _, _, gyy, _, gzz = gram = gram_of_rows(cuff_rows)
    trace = gxx + gyy + gzz
    det = _det_sym3(gram)
    # AM-GM on the two larger eigenvalues: lambda_min >= 4 det / trace^2.
    if not (0.0 < trace < math.inf and 4.0 * det / (trace * trace) >= _CLOSURE_GRAM_FLOOR * trace):
        return positive_spanning(-np.asarray(cuff_rows, dtype=float).T)
    v = cofactor_null_vector(cuff_rows)
    scale = math.sqrt(sum(x * x for x in v))
    if sum(v) < 0.0:
        scale = -scale
    v = [x / scale for x in v]
    lo, hi = min(v), max(v)
    return ClosureResult(lo > 0.0, 3, np.array(v), lo / hi)


def _det_sym3(g: tuple[float, float, float, float, float, float]) -> float:
    """det of the symmetric 3 x 3 matrix with upper triangle (xx, xy, xz, yy, yz, zz)."""
    xx, xy, xz, yy, yz, zz = g
    return xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz)


def cuff_jacobian(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """Shoulder cables' ``dl / dtheta`` [m/rad], (4, 3), theta a small rotation of the cuff.

    With the rotation vector theta of the upper arm about the shoulder centre (frame 0) as the
    coordinates, ``dl_i = u_i . (dtheta x r_i)``, so this is ``-moment_structure_matrix^T``
    and eq. 5 reads ``J_theta^T f + m = 0`` with m the shoulder moment the cables must supply
    (``cable4_kinematics.arm_loads``). ``J_s = J_theta E`` with E = [z_1 z_2 z_3]; unlike J_s
    it keeps rank 3 at q2 = 0, so the tension QP is solved in these coordinates.
    """
    return -moment_structure_matrix(q, routing).T


def shoulder_structure_matrix(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """Joint-space structure matrix of the shoulder: ``tau_s = A f_s``, A = -J_s^T, (3, 4) [m].

    Rank 2 at q2 = 0 (Table I's z_1 = z_3), where no actuator could produce tau1 != tau3.
    """
    return -cable_jacobian(q, routing)[SHOULDER_CABLES, SHOULDER_JOINTS].T


def elbow_structure_matrix(q: Sequence[float] | np.ndarray, routing: CableRouting) -> np.ndarray:
    """Joint-space structure matrix of the elbow: ``tau_e = A f_e``, A = -J_e^T, (1, 2) [m]."""
    return -cable_jacobian(q, routing)[ELBOW_CABLES, ELBOW_JOINTS].T


class ForceClosureWorkspace:
    """The force-closure ("controlled", paper sec. III) workspace of one fitted exoskeleton.

    A pose belongs to it if (1) the shoulder cables' moments on the upper-arm cuff positively
    span R^3 (``moment_structure_matrix``; the joint-space matrix loses rank at q2 = 0 by
    Table I's parametrisation, not by the cables), (2) the two elbow cables pull in opposite
    senses about the elbow axis, and (3) eq. 7-8's QP is feasible for the gravity load of
    ``arm`` with f_min <= f <= f_max (the shoulder in cuff-moment coordinates, ``cuff_jacobian``,
    so that the answer does not depend on Table I's parametrisation). Implements
    ``cable4_kinematics.WorkspaceCheck``.
    """

    def __init__(
        self,
        routing: CableRouting,
        arm: ArmDynamics,
        f_min_n: float = F_MIN_N,
        f_max_n: float = F_MAX_N,
    ) -> None:
        self.routing = routing
        self.arm = arm
        self._shoulder = TensionSolver(4, 3, f_min_n, f_max_n)
        self._elbow = TensionSolver(2, 1, f_min_n, f_max_n)
        # One forward-kinematics pass per pose (the same numbers as the module functions).
        self._cables = RoutingKinematics(routing)
        self._loads = ArmLoadModel(arm)
        self._arm_frames_differ = routing.dh != arm.dh

    def refusal(self, q: np.ndarray) -> str | None:
        """None if ``q`` [rad] (4,) is in the workspace, else which condition fails."""
        frames = chain_frames(q, self.routing.dh)
        geometry = self._cables.evaluate(frames)
        closure = shoulder_closure(geometry.cuff_jacobian.tolist())
        if not closure.closed:
            return (
                "shoulder cables lose force closure (moment rank "
                f"{closure.rank}, null-vector balance {closure.balance:.3f})"
            )
        jac = geometry.jacobian[ELBOW_CABLES, ELBOW_JOINTS]
        if not jac[0, 0] * jac[1, 0] < 0.0:
            return "elbow cables do not pull in opposite senses"
        if self._arm_frames_differ:
            frames = chain_frames(q, self.arm.dh)
        gravity = self._loads.gravity(frames)
        shoulder = self._shoulder.solve(geometry.cuff_jacobian, gravity.shoulder_moment_nm)
        if not shoulder.feasible:
            return (
                f"shoulder gravity load not reachable within the tension limits: {shoulder.fault}"
            )
        elbow = self._elbow.solve(jac, gravity.joint_torque_nm[ELBOW_JOINTS])
        if not elbow.feasible:
            return f"elbow gravity torque not reachable within the tension limits: {elbow.fault}"
        return None
