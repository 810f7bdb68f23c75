"""MJCF of the 4-DOF cable-driven exoskeleton worn by a humanoid arm (assets/cable4/README.md).

Frames follow Table I of paper 002 exactly (sim/control/cable4_kinematics.py): the ``base``
body is DH frame 0 at the gleno-humeral centre (x_0 down, y_0 forward, z_0 lateral for the right
arm), the ``upper_arm`` body is frame 3, ``forearm`` frame 4 and ``hand`` frame 5 (the grip
point). The three shoulder hinges live in the one ``upper_arm`` body: MuJoCo applies a body's
joints in order about axes that turn with the earlier ones, so local axes z, y, z give
R_3 = Rz(q1) Ry(q2) Rz(q3), which is Table I's rows 1-3, without massless bodies for frames 1-2.

The wearer is passive (the paper's experiment drove a humanoid robotic arm): segment masses,
CoMs and inertias are de Leva's for ``person`` (sim/anthropometry.py), mapped to the frames as
in ``ArmDynamics.of_arm``. Joints carry a little viscous damping standing in for the humanoid
arm's joint friction, ``JOINT_DAMPING_NMS_RAD``, and a small armature, ``JOINT_ARMATURE_KGM2``
(see there why it is needed), and are limited to Table II.

Cables: one spatial tendon per cable, straight from its Bowden exit site to its cuff anchor
site (the routing of sim/control/cable4_cables.py, numbers written with full precision so
that MuJoCo's tendon lengths equal ``cable_lengths``). Each tendon is driven by a ``motor``
with gear -1 and ctrlrange [0, 60] N (ctrllimited): the control is the tension, the actuator
force is that tension (>= 0) and its generalised force is ``-ten_J^T f``, so a cable can only
pull. ``tendonpos``/``tendonvel`` sensors give the free-span lengths and their rates,
``jointpos`` sensors the humanoid arm's joint angles. Visual geoms do not collide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.anthropometry import Arm, Person, arm_of
from sim.control.cable4_cables import (
    CABLE_NAMES,
    CableRouting,
    RoutingDesign,
    default_routing,
)
from sim.control.cable4_kinematics import TABLE_II, ArmDynamics, DHParameters
from sim.control.cable4_tension import F_MAX_N

# -- MJCF names, looked up once by the device ---------------------------------------------------
MODEL_NAME = "cable4"
BASE_BODY = "base"
UPPER_ARM_BODY = "upper_arm"
FOREARM_BODY = "forearm"
HAND_BODY = "hand"
JOINT_NAMES: tuple[str, ...] = (
    "q1_shoulder_flexion",
    "q2_shoulder_adduction",
    "q3_shoulder_rotation",
    "q4_elbow_flexion",
)
TENDON_NAMES: tuple[str, ...] = tuple(f"cable_{n}" for n in CABLE_NAMES)
EXIT_SITE_NAMES: tuple[str, ...] = tuple(f"exit_{n}" for n in CABLE_NAMES)
ANCHOR_SITE_NAMES: tuple[str, ...] = tuple(f"anchor_{n}" for n in CABLE_NAMES)
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"drive_{n}" for n in CABLE_NAMES)
LENGTH_SENSOR_NAMES: tuple[str, ...] = tuple(f"length_{n}" for n in CABLE_NAMES)
VELOCITY_SENSOR_NAMES: tuple[str, ...] = tuple(f"speed_{n}" for n in CABLE_NAMES)
JOINT_SENSOR_NAMES: tuple[str, ...] = tuple(f"angle_{n}" for n in JOINT_NAMES)
GRIP_SITE = "grip"
UPPER_ARM_CUFF_SITE = "upper_arm_cuff"
FOREARM_CUFF_SITE = "forearm_cuff"

DEFAULT_WEARER = Person(height_m=1.741, mass_kg=73.0, sex="male")
"""de Leva's reference male, standing in for the humanoid robotic arm of the experiment."""

SHOULDER_POS_M = (0.0, -0.19, 1.42)
"""World position of the gleno-humeral centre [m] (right shoulder of a 1.74 m adult; drawing
only, nothing depends on it)."""

FRAME0_IN_WORLD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
"""Columns x_0, y_0, z_0 in world coordinates (world: x forward, y left, z up)."""

JOINT_DAMPING_NMS_RAD = 0.1
"""Viscous damping of each humanoid-arm joint [N m s/rad], a small passive-joint friction."""

JOINT_ARMATURE_KGM2 = 0.005
"""Reflected rotor inertia of each humanoid-arm joint [kg m^2]. Needed, not decorative: Table I's
shoulder is a Z-Y-Z gimbal whose q1 and q3 axes align at q2 = 0, where the segments alone give a
singular joint-space inertia (MuJoCo's mjWARN_INERTIA). 0.005 kg m^2 is under 2 % of the arm's
inertia about the shoulder; the controller's arm model leaves it out."""

TIMESTEP_S = 0.001


class Cable4ModelError(ValueError):
    """A model-building parameter outside its valid range."""


@dataclass(frozen=True)
class Cable4Fit:
    """The exoskeleton fitted to one body.

    Attributes:
        arm: the body's segments (what MuJoCo simulates).
        dynamics: the same segments in the DH frames.
        routing: the cable routing on this body's Table I lengths.
    """

    arm: Arm
    dynamics: ArmDynamics
    routing: CableRouting

    @property
    def dh(self) -> DHParameters:
        """Table I of the body."""
        return self.dynamics.dh


def fit(
    person: Person = DEFAULT_WEARER, arm: Arm | None = None, design: RoutingDesign | None = None
) -> Cable4Fit:
    """Fit the exoskeleton to ``person`` (or to an explicit ``arm``, e.g. a scaled one)."""
    body = arm if arm is not None else arm_of(person)
    dynamics = ArmDynamics.of_arm(body)
    return Cable4Fit(arm=body, dynamics=dynamics, routing=default_routing(dynamics.dh, design))


def _f(v: float) -> str:
    # Shortest exact round-trip representation, so MJCF and Python hold the same doubles.
    x = float(v) + 0.0
    return repr(x)


def _v(v: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(_f(x) for x in v)


def _quat_x(angle_rad: float) -> str:
    return _v((math.cos(angle_rad / 2.0), math.sin(angle_rad / 2.0), 0.0, 0.0))


def _mat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a proper rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(
        math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2]
    )
    y = math.copysign(
        math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0]
    )
    z = math.copysign(
        math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1]
    )
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _range_deg(j: int) -> str:
    return _v((math.degrees(TABLE_II.lower_rad[j]), math.degrees(TABLE_II.upper_rad[j])))


def _inertial(dynamics: ArmDynamics, frame: int, indent: str) -> list[str]:
    lines = []
    for b in dynamics.bodies:
        if b.frame == frame:
            lines.append(
                f'{indent}<inertial pos="{_v(b.com_m)}" mass="{_f(b.mass_kg)}" '
                f'diaginertia="{_v(b.inertia_kgm2)}"/>'
            )
    return lines


def build_mjcf(
    fitted: Cable4Fit | None = None,
    shoulder_pos_m: tuple[float, float, float] = SHOULDER_POS_M,
    joint_damping_nms_rad: float = JOINT_DAMPING_NMS_RAD,
    joint_armature_kgm2: float = JOINT_ARMATURE_KGM2,
) -> str:
    """The MJCF text of the exoskeleton on ``fitted`` (default: ``fit()`` of DEFAULT_WEARER).

    Args:
        fitted: body and routing; build it with ``fit``.
        shoulder_pos_m: world position of the shoulder centre [m].
        joint_damping_nms_rad: passive damping of the humanoid arm's joints [N m s/rad], 0..5.
        joint_armature_kgm2: armature of each joint [kg m^2], 1e-4..0.1 (must be > 0, see
            JOINT_ARMATURE_KGM2).
    """
    ft = fitted if fitted is not None else fit()
    if not (math.isfinite(joint_damping_nms_rad) and 0.0 <= joint_damping_nms_rad <= 5.0):
        raise Cable4ModelError(
            f"joint_damping_nms_rad must be within 0..5 N m s/rad, got {joint_damping_nms_rad}"
        )
    if not (math.isfinite(joint_armature_kgm2) and 1e-4 <= joint_armature_kgm2 <= 0.1):
        raise Cable4ModelError(
            f"joint_armature_kgm2 must be within 1e-4..0.1 kg m^2, got {joint_armature_kgm2}"
        )
    dh, arm, routing = ft.dh, ft.arm, ft.routing
    rows = dh.rows
    forearm_len = arm.forearm.length_m
    design_cuff_x = float(np.mean([c.anchor_m[0] for c in routing.cables[:4]]))
    cuff_r = float(np.mean([math.hypot(c.anchor_m[1], c.anchor_m[2]) for c in routing.cables[:4]]))
    fore_x = routing.cables[4].anchor_m[0]
    fore_r = abs(routing.cables[4].anchor_m[1])
    base_quat = _v(_mat_to_quat(FRAME0_IN_WORLD))
    vis = 'contype="0" conaffinity="0"'
    sites: dict[str, dict[str, list[str]]] = {"exit": {}, "anchor": {}}  # body -> lines
    for c, en, an in zip(routing.cables, EXIT_SITE_NAMES, ANCHOR_SITE_NAMES, strict=True):
        sites["exit"].setdefault(c.exit_body, []).append(
            f'<site name="{en}" pos="{_v(c.exit_m)}" size="0.008" rgba="0.9 0.5 0.1 1"/>'
        )
        sites["anchor"].setdefault(c.anchor_body, []).append(
            f'<site name="{an}" pos="{_v(c.anchor_m)}" size="0.007" rgba="0.1 0.5 0.9 1"/>'
        )

    def body_sites(body: str, indent: str) -> list[str]:
        return [indent + s for s in sites["exit"].get(body, []) + sites["anchor"].get(body, [])]

    hub = "-0.12 0 0"
    struts = [
        f'      <geom type="capsule" fromto="{hub} {_v(c.exit_m)}" size="0.008" '
        f'rgba="0.6 0.6 0.65 0.6" {vis}/>'
        for c in routing.cables[:4]
    ]
    bracket = [
        f'        <geom type="capsule" fromto="{_f(c.exit_m[0])} 0 0 {_v(c.exit_m)}" size="0.006" '
        f'rgba="0.6 0.6 0.65 0.8" {vis}/>'
        for c in routing.cables[4:]
    ]
    lines = [
        f'<mujoco model="{MODEL_NAME}">',
        '  <compiler angle="degree" autolimits="true"/>',
        f'  <option timestep="{_f(TIMESTEP_S)}" integrator="implicitfast"/>',
        "  <default>",
        f'    <joint type="hinge" axis="0 0 1" limited="true" damping="{_f(joint_damping_nms_rad)}" '
        f'armature="{_f(joint_armature_kgm2)}"/>',
        '    <tendon width="0.0025" rgba="0.95 0.85 0.2 1"/>',
        "  </default>",
        "  <worldbody>",
        '    <light pos="0 -1 3" dir="0 0.3 -1"/>',
        f'    <geom name="floor" type="plane" size="2 2 0.05" rgba="0.85 0.85 0.85 1" {vis}/>',
        f'    <geom name="torso" type="box" pos="0 0 {_f(shoulder_pos_m[2] - 0.26)}" '
        f'size="0.10 0.15 0.28" rgba="0.7 0.7 0.75 0.5" {vis}/>',
        f'    <geom name="head" type="sphere" pos="0 0 {_f(shoulder_pos_m[2] + 0.2)}" size="0.1" '
        f'rgba="0.7 0.7 0.75 0.5" {vis}/>',
        f'    <body name="{BASE_BODY}" pos="{_v(shoulder_pos_m)}" quat="{base_quat}">',
        f'      <geom name="shoulder_cuff_hub" type="sphere" pos="{hub}" size="0.025" '
        f'rgba="0.6 0.6 0.65 0.8" {vis}/>',
        *struts,
        *body_sites("base", "      "),
        f'      <body name="{UPPER_ARM_BODY}">',
        f'        <joint name="{JOINT_NAMES[0]}" axis="0 0 1" range="{_range_deg(0)}"/>',
        f'        <joint name="{JOINT_NAMES[1]}" axis="0 1 0" range="{_range_deg(1)}"/>',
        f'        <joint name="{JOINT_NAMES[2]}" axis="0 0 1" range="{_range_deg(2)}"/>',
        *_inertial(ft.dynamics, 3, "        "),
        f'        <geom name="upper_arm" type="capsule" fromto="0.03 0 0 {_f(dh.l1_m - 0.03)} 0 0" '
        f'size="0.045" rgba="0.8 0.7 0.6 1" {vis}/>',
        f'        <geom name="upper_arm_cuff" type="cylinder" fromto="{_f(design_cuff_x - 0.01)} 0 0 '
        f'{_f(design_cuff_x + 0.01)} 0 0" size="{_f(cuff_r)}" rgba="0.6 0.6 0.65 0.35" {vis}/>',
        *bracket,
        f'        <site name="{UPPER_ARM_CUFF_SITE}" pos="{_f(design_cuff_x)} 0 0" size="0.01"/>',
        *body_sites("upper_arm", "        "),
        f'        <body name="{FOREARM_BODY}" pos="{_f(rows[3].a_m)} 0 0" '
        f'quat="{_quat_x(rows[3].alpha_rad)}">',
        f'          <joint name="{JOINT_NAMES[3]}" axis="0 0 1" range="{_range_deg(3)}"/>',
        *_inertial(ft.dynamics, 4, "          ")[:1],
        f'          <geom name="forearm" type="capsule" fromto="0.03 0 0 {_f(forearm_len)} 0 0" '
        f'size="0.035" rgba="0.8 0.7 0.6 1" {vis}/>',
        f'          <geom name="forearm_cuff" type="cylinder" fromto="{_f(fore_x - 0.01)} 0 0 '
        f'{_f(fore_x + 0.01)} 0 0" size="{_f(fore_r)}" rgba="0.6 0.6 0.65 0.35" {vis}/>',
        f'          <site name="{FOREARM_CUFF_SITE}" pos="{_f(fore_x)} 0 0" size="0.01"/>',
        *body_sites("forearm", "          "),
        f'          <body name="{HAND_BODY}" pos="{_f(rows[4].a_m)} 0 0">',
        *_hand_inertial(ft.dynamics, rows[4].a_m, "            "),
        f'            <geom name="hand" type="box" size="0.045 0.012 0.04" rgba="0.8 0.7 0.6 1" {vis}/>',
        f'            <site name="{GRIP_SITE}" size="0.01"/>',
        "          </body>",
        "        </body>",
        "      </body>",
        "    </body>",
        "  </worldbody>",
        "  <tendon>",
        *[
            f'    <spatial name="{t}"><site site="{e}"/><site site="{a}"/></spatial>'
            for t, e, a in zip(TENDON_NAMES, EXIT_SITE_NAMES, ANCHOR_SITE_NAMES, strict=True)
        ],
        "  </tendon>",
        "  <actuator>",
        *[
            f'    <motor name="{a}" tendon="{t}" gear="-1" ctrllimited="true" '
            f'ctrlrange="0 {_f(F_MAX_N)}"/>'
            for a, t in zip(ACTUATOR_NAMES, TENDON_NAMES, strict=True)
        ],
        "  </actuator>",
        "  <sensor>",
        *[
            f'    <tendonpos name="{s}" tendon="{t}"/>'
            for s, t in zip(LENGTH_SENSOR_NAMES, TENDON_NAMES, strict=True)
        ],
        *[
            f'    <tendonvel name="{s}" tendon="{t}"/>'
            for s, t in zip(VELOCITY_SENSOR_NAMES, TENDON_NAMES, strict=True)
        ],
        *[
            f'    <jointpos name="{s}" joint="{j}"/>'
            for s, j in zip(JOINT_SENSOR_NAMES, JOINT_NAMES, strict=True)
        ],
        "  </sensor>",
        "</mujoco>",
        "",
    ]
    return "\n".join(lines)


def _hand_inertial(dynamics: ArmDynamics, frame5_x: float, indent: str) -> list[str]:
    # The hand is the last frame-4 body; express its CoM relative to frame 5.
    hand = [b for b in dynamics.bodies if b.frame == 4][1:]
    return [
        f'{indent}<inertial pos="{_v((b.com_m[0] - frame5_x, b.com_m[1], b.com_m[2]))}" '
        f'mass="{_f(b.mass_kg)}" diaginertia="{_v(b.inertia_kgm2)}"/>'
        for b in hand
    ]


def compile_model(fitted: Cable4Fit | None = None, **kwargs: object) -> mujoco.MjModel:
    """``build_mjcf`` compiled into an MjModel (same keyword arguments)."""
    return mujoco.MjModel.from_xml_string(build_mjcf(fitted, **kwargs))  # type: ignore[arg-type]


def tendon_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Dense tendon Jacobian dL/dqvel (ntendon, nv) [m/rad] of the last mj_forward/mj_step.

    MuJoCo keeps ``ten_J`` in compressed-row form (``ten_J_rownnz`` etc.).
    """
    out = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(
        out, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind
    )
    return out


@dataclass(frozen=True)
class Cable4Ids:
    """Indices into MjModel/MjData, looked up once.

    Attributes:
        qpos: qpos address of q1..q4 (4,). dof: dof address of q1..q4 (4,).
        tendon: tendon id per cable (6,). actuator: actuator id per cable (6,).
        length_adr, velocity_adr: sensordata address of each cable's length / rate (6,).
        joint_adr: sensordata address of each joint angle (4,).
        base, upper_arm, forearm, hand: body ids. grip: site id of the grip point.
    """

    qpos: tuple[int, ...]
    dof: tuple[int, ...]
    tendon: tuple[int, ...]
    actuator: tuple[int, ...]
    length_adr: tuple[int, ...]
    velocity_adr: tuple[int, ...]
    joint_adr: tuple[int, ...]
    base: int
    upper_arm: int
    forearm: int
    hand: int
    grip: int

    @staticmethod
    def of(model: mujoco.MjModel) -> Cable4Ids:
        """Look every name up; KeyError if the model is not a cable4 model."""

        def ident(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise KeyError(f"{kind.name} {name!r} not in the model")
            return int(i)

        j = [ident(mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        sensor = mujoco.mjtObj.mjOBJ_SENSOR
        return Cable4Ids(
            qpos=tuple(int(model.jnt_qposadr[i]) for i in j),
            dof=tuple(int(model.jnt_dofadr[i]) for i in j),
            tendon=tuple(ident(mujoco.mjtObj.mjOBJ_TENDON, n) for n in TENDON_NAMES),
            actuator=tuple(ident(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATOR_NAMES),
            length_adr=tuple(int(model.sensor_adr[ident(sensor, n)]) for n in LENGTH_SENSOR_NAMES),
            velocity_adr=tuple(
                int(model.sensor_adr[ident(sensor, n)]) for n in VELOCITY_SENSOR_NAMES
            ),
            joint_adr=tuple(int(model.sensor_adr[ident(sensor, n)]) for n in JOINT_SENSOR_NAMES),
            base=ident(mujoco.mjtObj.mjOBJ_BODY, BASE_BODY),
            upper_arm=ident(mujoco.mjtObj.mjOBJ_BODY, UPPER_ARM_BODY),
            forearm=ident(mujoco.mjtObj.mjOBJ_BODY, FOREARM_BODY),
            hand=ident(mujoco.mjtObj.mjOBJ_BODY, HAND_BODY),
            grip=ident(mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE),
        )
