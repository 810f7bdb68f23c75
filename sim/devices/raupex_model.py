"""MJCF model of RAUPEX worn by a simulated person (Tran & Tran, sec. 2, Fig. 1, Tables 1-2).

The robot: a torso frame fixed in the world (the paper's stationary frame carrying motors and
harmonic drives), a shoulder link on a passive shoulder abduction/adduction hinge, the upper-arm
link on the actuated shoulder flexion/extension hinge, the forearm link on the actuated elbow
flexion/extension hinge, and a handle on a passive wrist hinge. The wearer: upper arm, forearm and
hand (de Leva segments from :mod:`sim.anthropometry`) as separate bodies with their own shoulder
abduction, shoulder flexion and elbow hinges (theta_O), the hand fused to the forearm. Every number
and its source is listed in assets/raupex/README.md.

Frames: z up, x forward, y to the wearer's left; the device is worn on the right arm. All angles
are zero with the arm hanging and positive in flexion / abduction, as in
:mod:`sim.control.raupex_dynamics` (eq. 2-4). Joint axes of robot and wearer coincide at the
shoulder; the elbows coincide when the link length equals the wearer's upper-arm length.

Cuffs (``attachment="cuffs"``): each cuff is a zero-rest-length linear spring (MuJoCo spatial
tendon with stiffness and damping) between a site on the robot link and a site on the wearer's
segment that coincide at qpos0. Its force is exactly ``k`` times the site separation, so the
deformation is a measurable, calibrated quantity like the strain-gauge TIFS belts: the
``*_deformation`` sensors give the wearer site's position in the robot cuff-site frame, whose axes
are (normal, lateral, axial): normal = the direction the cuff moves under positive flexion of its
link, lateral = outward (-y at qpos0), axial = distal along the link. :func:`tifs_force_n` turns
them into the (2, 2) cuff forces the controllers take. ``attachment="rigid"`` fuses the wearer's
segments into the robot links (no wearer hinges: the paper's combined model, l_O = l_R);
``attachment="none"`` leaves the wearer out.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.anthropometry import Arm, Segment
from sim.control.raupex_dynamics import (
    ELBOW_FLEXION_RANGE_DEG,
    JOINT_GEAR_RATIO,
    JOINT_TORQUE_LIMIT_NM,
    SHOULDER_ABDUCTION_RANGE_DEG,
    SHOULDER_FLEXION_RANGE_DEG,
    WRIST_RANGE_DEG,
    ChainParams,
    CuffGeometry,
    FrictionParams,
    MassProps,
    combine,
)

FloatArray = NDArray[np.float64]
Attachment = Literal["cuffs", "rigid", "none"]
ATTACHMENTS: tuple[Attachment, ...] = ("cuffs", "rigid", "none")

# --- names (the only place they are spelled) ------------------------------------------------
TORSO_BODY = "raupex/torso"
SHOULDER_LINK_BODY = "raupex/shoulder_link"
UPPER_ARM_LINK_BODY = "raupex/upper_arm_link"
FOREARM_LINK_BODY = "raupex/forearm_link"
HANDLE_BODY = "raupex/handle"

ABDUCTION_JOINT = "raupex/shoulder_abduction"
SHOULDER_JOINT = "raupex/shoulder_flexion"
ELBOW_JOINT = "raupex/elbow_flexion"
WRIST_JOINT = "raupex/wrist"
ACTUATED_JOINTS: tuple[str, str] = (SHOULDER_JOINT, ELBOW_JOINT)
PASSIVE_JOINTS: tuple[str, str] = (ABDUCTION_JOINT, WRIST_JOINT)

SHOULDER_ACTUATOR = "raupex/shoulder_motor"
ELBOW_ACTUATOR = "raupex/elbow_motor"
ACTUATORS: tuple[str, str] = (SHOULDER_ACTUATOR, ELBOW_ACTUATOR)

WEARER_UPPER_ARM_BODY = "wearer/upper_arm"
WEARER_FOREARM_BODY = "wearer/forearm"
WEARER_HAND_BODY = "wearer/hand"
WEARER_ABDUCTION_JOINT = "wearer/shoulder_abduction"
WEARER_SHOULDER_JOINT = "wearer/shoulder_flexion"
WEARER_ELBOW_JOINT = "wearer/elbow_flexion"
WEARER_FLEXION_JOINTS: tuple[str, str] = (WEARER_SHOULDER_JOINT, WEARER_ELBOW_JOINT)
WEARER_ABDUCTION_ACTUATOR = "wearer/shoulder_abduction_torque"
WEARER_SHOULDER_ACTUATOR = "wearer/shoulder_flexion_torque"
WEARER_ELBOW_ACTUATOR = "wearer/elbow_flexion_torque"
WEARER_ACTUATORS: tuple[str, ...] = (
    WEARER_ABDUCTION_ACTUATOR,
    WEARER_SHOULDER_ACTUATOR,
    WEARER_ELBOW_ACTUATOR,
)

ROBOT_CUFF_SITES: tuple[str, str] = ("raupex/upper_cuff", "raupex/fore_cuff")
WEARER_CUFF_SITES: tuple[str, str] = ("wearer/upper_cuff", "wearer/fore_cuff")
CUFF_TENDONS: tuple[str, str] = ("raupex/upper_cuff_spring", "raupex/fore_cuff_spring")
HANDLE_SITE = "raupex/handle_grip"

ENCODER_SENSORS: tuple[str, str] = ("raupex/shoulder_angle", "raupex/elbow_angle")
VELOCITY_SENSORS: tuple[str, str] = ("raupex/shoulder_velocity", "raupex/elbow_velocity")
TORQUE_SENSORS: tuple[str, str] = ("raupex/shoulder_torque", "raupex/elbow_torque")
CUFF_DEFORMATION_SENSORS: tuple[str, str] = (
    "raupex/upper_cuff_deformation",
    "raupex/fore_cuff_deformation",
)
WEARER_ANGLE_SENSORS: tuple[str, str] = ("wearer/shoulder_angle", "wearer/elbow_angle")
WEARER_VELOCITY_SENSORS: tuple[str, str] = ("wearer/shoulder_velocity", "wearer/elbow_velocity")
INCLINOMETER_AXIS_SENSORS: tuple[str, str] = ("wearer/upper_arm_axis", "wearer/forearm_axis")

# --- robot numbers (sources in assets/raupex/README.md) -------------------------------------
UPPER_ARM_LINK_RANGE_M: tuple[float, float] = (0.250, 0.290)  # Table 2
FOREARM_LINK_RANGE_M: tuple[float, float] = (0.220, 0.270)  # Table 2
# Table 2: 5.25 kg without the torso; split between the moving parts is an estimate.
SHOULDER_LINK_MASS_KG = 1.50
UPPER_ARM_LINK_MASS_KG = 2.00
FOREARM_LINK_MASS_KG = 1.50
HANDLE_MASS_KG = 0.25
LINK_COM_FRACTION = 0.45  # uniform bars plus the driven pulley at the proximal joint axis
HANDLE_COM_BEYOND_WRIST_M = 0.06
HANDLE_GRIP_LENGTH_M = 0.12
HANDLE_GRIP_RADIUS_M = 0.015
LINK_RADIUS_M = 0.03  # for the small moment about the link's long axis
LINK_LATERAL_OFFSET_M = 0.07  # bars run outside the arm (visual only)
# Motor rotor + harmonic-drive wave generator, estimate (no data sheet available).
ROTOR_INERTIA_KGM2 = 2.0e-5
# Eq. 5 robot friction, estimate: Coulomb 2 % of the rated joint torque, viscous another 2 % at
# the top exercise speed 3 pi/2 rad/s.
COULOMB_FRACTION = 0.02
TOP_SPEED_RAD_S = 1.5 * math.pi
ABDUCTION_DAMPING_NMS = 0.5
ABDUCTION_FRICTION_NM = 0.2
ABDUCTION_ARMATURE_KGM2 = 0.01
WRIST_DAMPING_NMS = 0.02
WRIST_FRICTION_NM = 0.01
WRIST_ARMATURE_KGM2 = 1.0e-4
# Wearer passive joint damping D_O of eq. 5, estimate.
WEARER_DAMPING_NMS: tuple[float, float, float] = (0.3, 0.3, 0.15)  # abduction, shoulder, elbow
# Ceiling on the simulated wearer's joint torques (healthy isometric strength, estimate).
WEARER_TORQUE_LIMIT_NM: tuple[float, float, float] = (60.0, 80.0, 70.0)
# Table 1, human model column [deg].
WEARER_SHOULDER_FLEXION_RANGE_DEG = (-32.0, 178.0)
WEARER_ABDUCTION_RANGE_DEG = (-15.0, 95.0)
WEARER_ELBOW_RANGE_DEG = (0.0, 152.0)


class RaupexModelError(ValueError):
    """A model specification value is outside what the device can be set to."""


@dataclass(frozen=True)
class RaupexModelSpec:
    """Geometry and options of one RAUPEX model instance.

    Attributes:
        upper_arm_link_m: shoulder-to-elbow axis distance of the robot [m], 0.250..0.290 (Table 2).
        forearm_link_m: elbow-to-wrist axis distance of the robot [m], 0.220..0.270 (Table 2).
        attachment: "cuffs" (compliant, wearer with own hinges), "rigid" (wearer fused into the
            links) or "none" (robot alone).
        passive_joints: include the passive shoulder abduction and wrist hinges (and the wearer's
            abduction); False fuses them at 0, leaving the planar 2-DOF chain.
        cuff_stiffness_n_m: k of each cuff spring [N/m], 200..20000. Default 2000 N/m: soft
            tissue under a strap, 1-10 N/mm in exoskeleton interface studies, lower end because
            the belt itself is the TIFS spring element (estimate).
        cuff_damping_n_s_m: damping of each cuff spring along its stretch [N s/m], >= 0.
        upper_cuff_fraction: upper-arm cuff centre as a fraction of the link length, 0.2..0.9.
        fore_cuff_fraction: forearm cuff centre as a fraction of the link length, 0.2..0.9.
        shoulder_height_m: height of the shoulder joint centre above the floor [m], 0.8..2.0.
        timestep_s: MuJoCo timestep [s], 1e-4..5e-3.
    """

    upper_arm_link_m: float = 0.270
    forearm_link_m: float = 0.245
    attachment: Attachment = "cuffs"
    passive_joints: bool = True
    cuff_stiffness_n_m: float = 2000.0
    cuff_damping_n_s_m: float = 50.0
    upper_cuff_fraction: float = 0.55
    fore_cuff_fraction: float = 0.60
    shoulder_height_m: float = 1.40
    timestep_s: float = 0.001

    def __post_init__(self) -> None:
        checks: tuple[tuple[str, float, float], ...] = (
            ("upper_arm_link_m", *UPPER_ARM_LINK_RANGE_M),
            ("forearm_link_m", *FOREARM_LINK_RANGE_M),
            ("cuff_stiffness_n_m", 200.0, 20000.0),
            ("cuff_damping_n_s_m", 0.0, 1000.0),
            ("upper_cuff_fraction", 0.2, 0.9),
            ("fore_cuff_fraction", 0.2, 0.9),
            ("shoulder_height_m", 0.8, 2.0),
            ("timestep_s", 1e-4, 5e-3),
        )
        for name, lo, hi in checks:
            v = getattr(self, name)
            if not (
                isinstance(v, int | float) and math.isfinite(v) and lo - 1e-12 <= v <= hi + 1e-12
            ):
                raise RaupexModelError(f"{name} must be within {lo:g}..{hi:g}, got {v!r}")
        if self.attachment not in ATTACHMENTS:
            raise RaupexModelError(
                f"attachment must be one of {ATTACHMENTS}, got {self.attachment!r}"
            )

    @property
    def upper_cuff_m(self) -> float:
        """Upper-arm cuff centre from the shoulder axis [m]."""
        return self.upper_cuff_fraction * self.upper_arm_link_m

    @property
    def fore_cuff_m(self) -> float:
        """Forearm cuff centre from the elbow axis [m]."""
        return self.fore_cuff_fraction * self.forearm_link_m


def fitted_link_lengths(arm: Arm) -> tuple[float, float]:
    """Robot link lengths set to the wearer's segments, clipped to the slider range [m]."""
    lo1, hi1 = UPPER_ARM_LINK_RANGE_M
    lo2, hi2 = FOREARM_LINK_RANGE_M
    return (
        min(max(arm.upper_arm.length_m, lo1), hi1),
        min(max(arm.forearm.length_m, lo2), hi2),
    )


# --- mass properties shared by the MJCF and the chain parameters ------------------------------


def _rod_inertia(mass: float, length: float) -> tuple[float, float, float]:
    """(Ixx, Iyy, Izz) about the CoM of a slender link along z [kg m^2]."""
    transverse = mass * length**2 / 12.0
    return (transverse, transverse, 0.5 * mass * LINK_RADIUS_M**2)


def _handle_inertia() -> tuple[float, float, float]:
    # Grip bar along the link's normal (x) axis.
    m, r, length = HANDLE_MASS_KG, HANDLE_GRIP_RADIUS_M, HANDLE_GRIP_LENGTH_M
    across = m * (3.0 * r**2 + length**2) / 12.0
    return (0.5 * m * r**2, across, across)


def _segment_inertia(seg: Segment) -> tuple[float, float, float]:
    # de Leva's (sagittal, transverse, longitudinal) = about (antero-posterior x, medio-lateral y,
    # long z) axes of a segment hanging along -z; flexion turns about y.
    return seg.inertia_kgm2


def _segment_props(seg: Segment, offset_m: float = 0.0) -> MassProps:
    return MassProps(seg.mass_kg, offset_m + seg.com_m, _segment_inertia(seg)[1])


def reflected_rotor_inertia_kgm2() -> tuple[float, float]:
    """Motor-side inertia seen at each actuated joint, J_rotor N^2 [kg m^2]."""
    return (
        ROTOR_INERTIA_KGM2 * JOINT_GEAR_RATIO[0] ** 2,
        ROTOR_INERTIA_KGM2 * JOINT_GEAR_RATIO[1] ** 2,
    )


def robot_friction_params(smoothing_velocity_rad_s: float = 0.05) -> FrictionParams:
    """Eq. 5 parameters of the model's robot and wearer joints (shoulder, elbow)."""
    coulomb = tuple(COULOMB_FRACTION * t for t in JOINT_TORQUE_LIMIT_NM)
    viscous = tuple(c / TOP_SPEED_RAD_S for c in coulomb)
    return FrictionParams(
        viscous_robot_nms=viscous,  # type: ignore[arg-type]
        coulomb_robot_nm=coulomb,  # type: ignore[arg-type]
        viscous_operator_nms=(WEARER_DAMPING_NMS[1], WEARER_DAMPING_NMS[2]),
        smoothing_velocity_rad_s=smoothing_velocity_rad_s,
    )


def robot_chain_params(spec: RaupexModelSpec) -> ChainParams:
    """Eq. 2-4 parameters of the robot alone as modelled (handle fused at wrist 0)."""
    l1, l2 = spec.upper_arm_link_m, spec.forearm_link_m
    link1 = MassProps(
        UPPER_ARM_LINK_MASS_KG, LINK_COM_FRACTION * l1, _rod_inertia(UPPER_ARM_LINK_MASS_KG, l1)[1]
    )
    forearm = MassProps(
        FOREARM_LINK_MASS_KG, LINK_COM_FRACTION * l2, _rod_inertia(FOREARM_LINK_MASS_KG, l2)[1]
    )
    handle = MassProps(HANDLE_MASS_KG, l2 + HANDLE_COM_BEYOND_WRIST_M, _handle_inertia()[1])
    return ChainParams(
        l1_m=l1,
        link1=link1,
        link2=combine(forearm, handle),
        rotor_inertia_kgm2=reflected_rotor_inertia_kgm2(),
    )


def combined_chain_params(spec: RaupexModelSpec, arm: Arm) -> ChainParams:
    """Eq. 2-4 parameters of robot + wearer with the wearer fused into the links.

    This is the paper's combined model (m_1 = m_O1 + m_R1, ...) and exactly the dynamics of the
    ``attachment="rigid"`` model: the wearer's upper arm hangs from the shoulder axis, the forearm
    and hand from the robot's elbow axis.
    """
    robot = robot_chain_params(spec)
    link1 = combine(robot.link1, _segment_props(arm.upper_arm))
    hand = _segment_props(arm.hand, arm.forearm.length_m)
    link2 = combine(robot.link2, _segment_props(arm.forearm), hand)
    return ChainParams(
        l1_m=robot.l1_m, link1=link1, link2=link2, rotor_inertia_kgm2=robot.rotor_inertia_kgm2
    )


def cuff_geometry(spec: RaupexModelSpec) -> CuffGeometry:
    """Cuff positions on the robot links (for the cuff Jacobian of the controllers)."""
    return CuffGeometry(
        l1_m=spec.upper_arm_link_m, upper_cuff_m=spec.upper_cuff_m, fore_cuff_m=spec.fore_cuff_m
    )


def tifs_force_n(deformation_m: ArrayLike, spec: RaupexModelSpec) -> FloatArray:
    """Cuff forces of the wearer on the robot [N], shape (2, 2) (rows cuffs, cols normal/axial).

    Args:
        deformation_m: the two ``*_deformation`` sensor readings [m], shape (2, 3) as
            (normal, lateral, axial) per cuff.
    """
    d = np.asarray(deformation_m, dtype=np.float64)
    if d.shape != (2, 3):
        raise RaupexModelError(f"deformation_m must have shape (2, 3), got {d.shape}")
    return spec.cuff_stiffness_n_m * d[:, [0, 2]]


def inclination_from_axis(z_axis: ArrayLike) -> float:
    """Segment inclination in the flexion plane from a ``*_axis`` sensor (body z in world) [rad].

    A segment hangs along its body -z; the inclination from the downward vertical, positive
    forward, is what the paper's inclinometers report (sec. 3.1).
    """
    z = np.asarray(z_axis, dtype=np.float64)
    distal = -z
    return math.atan2(distal[0], -distal[2])


# --- MJCF ------------------------------------------------------------------------------------

_SKIN = "0.85 0.7 0.6 1"
_METAL = "0.6 0.65 0.7 1"
_DARK = "0.4 0.45 0.5 1"


def _f(x: float) -> str:
    return f"{x:.12g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _range(deg: tuple[float, float]) -> str:
    return _v(math.radians(deg[0]), math.radians(deg[1]))


def _el(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k: v for k, v in attrs.items() if v != ""})


def _inertial(
    body: ET.Element, mass: float, com_z: float, inertia: tuple[float, float, float]
) -> None:
    _el(body, "inertial", pos=_v(0.0, 0.0, com_z), mass=_f(mass), diaginertia=_v(*inertia))


def _hinge(
    body: ET.Element,
    name: str,
    axis: str,
    range_deg: tuple[float, float],
    damping: float,
    friction: float = 0.0,
    armature: float = 0.0,
) -> None:
    _el(
        body,
        "joint",
        name=name,
        type="hinge",
        axis=axis,
        range=_range(range_deg),
        damping=_f(damping),
        frictionloss=_f(friction),
        armature=_f(armature),
    )


def _bar(body: ET.Element, length: float, pivot_radius: float) -> None:
    lat = -LINK_LATERAL_OFFSET_M
    _el(
        body,
        "geom",
        type="capsule",
        fromto=_v(0, lat, 0, 0, lat, -length),
        size="0.015",
        rgba=_METAL,
    )
    _el(
        body,
        "geom",
        type="cylinder",
        fromto=_v(0, lat - 0.02, 0, 0, lat + 0.02, 0),
        size=_f(pivot_radius),
        rgba=_DARK,
    )


def _segment(body: ET.Element, seg: Segment, radius: float) -> None:
    _inertial(body, seg.mass_kg, -seg.com_m, _segment_inertia(seg))
    _el(
        body,
        "geom",
        type="capsule",
        fromto=_v(0, 0, 0, 0, 0, -seg.length_m),
        size=_f(radius),
        rgba=_SKIN,
    )


def _wearer_forearm(
    parent: ET.Element, arm: Arm, pos_z: float, with_joint: bool, cuff_site_z: float | None
) -> None:
    fa = _el(parent, "body", name=WEARER_FOREARM_BODY, pos=_v(0, 0, pos_z))
    if with_joint:
        _hinge(fa, WEARER_ELBOW_JOINT, "0 -1 0", WEARER_ELBOW_RANGE_DEG, WEARER_DAMPING_NMS[2])
    _segment(fa, arm.forearm, 0.035)
    if cuff_site_z is not None:
        _el(fa, "site", name=WEARER_CUFF_SITES[1], pos=_v(0, 0, cuff_site_z), size="0.008")
    hand = _el(fa, "body", name=WEARER_HAND_BODY, pos=_v(0, 0, -arm.forearm.length_m))
    _segment(hand, arm.hand, 0.03)


def _robot(world: ET.Element, spec: RaupexModelSpec, arm: Arm | None) -> None:
    l1, l2 = spec.upper_arm_link_m, spec.forearm_link_m
    fric = robot_friction_params()
    rotor = reflected_rotor_inertia_kgm2()
    cuffs = spec.attachment == "cuffs"
    rigid = spec.attachment == "rigid" and arm is not None
    # Robot cuff-site frame: x normal, y lateral (outward), z distal (180 deg about x).
    cuff_quat = "0 1 0 0"

    torso = _el(world, "body", name=TORSO_BODY, pos=_v(0, 0, spec.shoulder_height_m))
    _el(torso, "geom", type="box", pos="-0.16 0.15 -0.2", size="0.05 0.2 0.3", rgba=_DARK)

    shoulder = _el(torso, "body", name=SHOULDER_LINK_BODY)
    if spec.passive_joints:
        _hinge(
            shoulder,
            ABDUCTION_JOINT,
            "-1 0 0",
            SHOULDER_ABDUCTION_RANGE_DEG,
            ABDUCTION_DAMPING_NMS,
            ABDUCTION_FRICTION_NM,
            ABDUCTION_ARMATURE_KGM2,
        )
    _el(
        shoulder,
        "inertial",
        pos="-0.03 0 0.04",
        mass=_f(SHOULDER_LINK_MASS_KG),
        diaginertia="0.004 0.004 0.003",
    )
    _el(
        shoulder,
        "geom",
        type="box",
        pos=_v(-0.03, -LINK_LATERAL_OFFSET_M, 0.04),
        size="0.04 0.03 0.05",
        rgba=_DARK,
    )

    upper = _el(shoulder, "body", name=UPPER_ARM_LINK_BODY)
    _hinge(
        upper,
        SHOULDER_JOINT,
        "0 -1 0",
        SHOULDER_FLEXION_RANGE_DEG,
        fric.viscous_robot_nms[0],
        fric.coulomb_robot_nm[0],
        rotor[0],
    )
    _inertial(
        upper,
        UPPER_ARM_LINK_MASS_KG,
        -LINK_COM_FRACTION * l1,
        _rod_inertia(UPPER_ARM_LINK_MASS_KG, l1),
    )
    _bar(upper, l1, 0.045)
    if cuffs:
        _el(
            upper,
            "site",
            name=ROBOT_CUFF_SITES[0],
            pos=_v(0, 0, -spec.upper_cuff_m),
            quat=cuff_quat,
            size="0.01",
        )
    if rigid:
        assert arm is not None
        _segment(_el(upper, "body", name=WEARER_UPPER_ARM_BODY), arm.upper_arm, 0.045)

    fore = _el(upper, "body", name=FOREARM_LINK_BODY, pos=_v(0, 0, -l1))
    _hinge(
        fore,
        ELBOW_JOINT,
        "0 -1 0",
        ELBOW_FLEXION_RANGE_DEG,
        fric.viscous_robot_nms[1],
        fric.coulomb_robot_nm[1],
        rotor[1],
    )
    _inertial(
        fore, FOREARM_LINK_MASS_KG, -LINK_COM_FRACTION * l2, _rod_inertia(FOREARM_LINK_MASS_KG, l2)
    )
    _bar(fore, l2, 0.04)
    if cuffs:
        _el(
            fore,
            "site",
            name=ROBOT_CUFF_SITES[1],
            pos=_v(0, 0, -spec.fore_cuff_m),
            quat=cuff_quat,
            size="0.01",
        )
    if rigid:
        assert arm is not None
        _wearer_forearm(fore, arm, 0.0, with_joint=False, cuff_site_z=None)

    handle = _el(fore, "body", name=HANDLE_BODY, pos=_v(0, 0, -l2))
    if spec.passive_joints:
        _hinge(
            handle,
            WRIST_JOINT,
            "0 -1 0",
            WRIST_RANGE_DEG,
            WRIST_DAMPING_NMS,
            WRIST_FRICTION_NM,
            WRIST_ARMATURE_KGM2,
        )
    grip_z = -HANDLE_COM_BEYOND_WRIST_M
    half = HANDLE_GRIP_LENGTH_M / 2.0
    _inertial(handle, HANDLE_MASS_KG, grip_z, _handle_inertia())
    _el(
        handle,
        "geom",
        type="cylinder",
        fromto=_v(-half, 0, grip_z, half, 0, grip_z),
        size=_f(HANDLE_GRIP_RADIUS_M),
        rgba="0.2 0.2 0.2 1",
    )
    _el(handle, "site", name=HANDLE_SITE, pos=_v(0, 0, grip_z), size="0.01")


def _cuffed_wearer(world: ET.Element, spec: RaupexModelSpec, arm: Arm) -> None:
    ua = arm.upper_arm
    trunk = _el(world, "body", name="wearer/trunk", pos=_v(0, 0, spec.shoulder_height_m))
    _el(
        trunk,
        "geom",
        type="capsule",
        fromto="0 0.18 -0.05 0 0.18 -0.55",
        size="0.13",
        rgba="0.85 0.7 0.6 0.5",
    )
    # Neck and head on the trunk's midline: visual only (the trunk is fixed), so that the
    # figure in the console reads as a person, not a capsule.
    _el(
        trunk,
        "geom",
        type="capsule",
        fromto="0 0.18 0.04 0 0.18 0.17",
        size="0.045",
        rgba="0.85 0.7 0.6 1",
    )
    _el(trunk, "geom", type="sphere", pos="0 0.18 0.27", size="0.1", rgba="0.85 0.7 0.6 1")
    upper = _el(trunk, "body", name=WEARER_UPPER_ARM_BODY)
    if spec.passive_joints:
        _hinge(
            upper,
            WEARER_ABDUCTION_JOINT,
            "-1 0 0",
            WEARER_ABDUCTION_RANGE_DEG,
            WEARER_DAMPING_NMS[0],
        )
    _hinge(
        upper,
        WEARER_SHOULDER_JOINT,
        "0 -1 0",
        WEARER_SHOULDER_FLEXION_RANGE_DEG,
        WEARER_DAMPING_NMS[1],
    )
    _segment(upper, ua, 0.045)
    _el(upper, "site", name=WEARER_CUFF_SITES[0], pos=_v(0, 0, -spec.upper_cuff_m), size="0.008")
    # The forearm site coincides with the robot's at qpos0 (arm hanging), whatever the mismatch
    # between the robot link and the wearer's upper arm.
    fore_site_z = -(spec.upper_arm_link_m + spec.fore_cuff_m - ua.length_m)
    _wearer_forearm(upper, arm, -ua.length_m, with_joint=True, cuff_site_z=fore_site_z)


def _motor(parent: ET.Element, name: str, joint: str, limit: float) -> None:
    _el(
        parent,
        "motor",
        name=name,
        joint=joint,
        gear="1",
        ctrlrange=_v(-limit, limit),
        forcerange=_v(-limit, limit),
    )


def build_mjcf(spec: RaupexModelSpec, arm: Arm | None = None) -> str:
    """MJCF text of RAUPEX (and the wearer, unless ``spec.attachment == "none"``).

    Args:
        spec: geometry and options.
        arm: the wearer's arm segments; required unless ``attachment == "none"``.
    """
    if spec.attachment != "none" and arm is None:
        raise RaupexModelError(f"attachment={spec.attachment!r} needs the wearer's arm")
    cuffs = spec.attachment == "cuffs"
    wearer = arm if spec.attachment != "none" else None

    root = ET.Element("mujoco", model="raupex")
    _el(root, "compiler", angle="radian", autolimits="true")
    _el(root, "option", timestep=_f(spec.timestep_s), integrator="implicitfast")
    default = _el(root, "default")
    # Visual geometry only: the interaction runs through the cuffs, not through contacts.
    _el(default, "geom", contype="0", conaffinity="0", group="1")
    _el(default, "site", group="2", rgba="0.9 0.2 0.2 1")
    world = _el(root, "worldbody")
    _el(world, "light", pos="1 -1 3", dir="-0.3 0.3 -1", directional="true")
    _el(world, "geom", name="floor", type="plane", size="2 2 0.05", rgba="0.8 0.8 0.8 1")
    _el(
        world,
        "camera",
        name="side",
        pos=_v(0.2, -2.2, spec.shoulder_height_m - 0.2),
        xyaxes="1 0 0 0 0 1",
    )
    _robot(world, spec, wearer)
    if cuffs and wearer is not None:
        _cuffed_wearer(world, spec, wearer)
        tendon = _el(root, "tendon")
        for name, rs, ws in zip(CUFF_TENDONS, ROBOT_CUFF_SITES, WEARER_CUFF_SITES, strict=True):
            spring = _el(
                tendon,
                "spatial",
                name=name,
                stiffness=_f(spec.cuff_stiffness_n_m),
                damping=_f(spec.cuff_damping_n_s_m),
                springlength="0",
                width="0.004",
                rgba="0.9 0.2 0.2 1",
            )
            _el(spring, "site", site=rs)
            _el(spring, "site", site=ws)

    actuator = _el(root, "actuator")
    for name, joint, limit in zip(ACTUATORS, ACTUATED_JOINTS, JOINT_TORQUE_LIMIT_NM, strict=True):
        _motor(actuator, name, joint, limit)
    sensor = _el(root, "sensor")
    for s, j in zip(ENCODER_SENSORS, ACTUATED_JOINTS, strict=True):
        _el(sensor, "jointpos", name=s, joint=j)
    for s, j in zip(VELOCITY_SENSORS, ACTUATED_JOINTS, strict=True):
        _el(sensor, "jointvel", name=s, joint=j)
    for s, a in zip(TORQUE_SENSORS, ACTUATORS, strict=True):
        _el(sensor, "actuatorfrc", name=s, actuator=a)
    if cuffs:
        wearer_joints = (WEARER_ABDUCTION_JOINT, *WEARER_FLEXION_JOINTS)
        for name, joint, limit in zip(
            WEARER_ACTUATORS, wearer_joints, WEARER_TORQUE_LIMIT_NM, strict=True
        ):
            if spec.passive_joints or joint != WEARER_ABDUCTION_JOINT:
                _motor(actuator, name, joint, limit)
        for s, ws, rs in zip(
            CUFF_DEFORMATION_SENSORS, WEARER_CUFF_SITES, ROBOT_CUFF_SITES, strict=True
        ):
            _el(sensor, "framepos", name=s, objtype="site", objname=ws, reftype="site", refname=rs)
        for s, j in zip(WEARER_ANGLE_SENSORS, WEARER_FLEXION_JOINTS, strict=True):
            _el(sensor, "jointpos", name=s, joint=j)
        for s, j in zip(WEARER_VELOCITY_SENSORS, WEARER_FLEXION_JOINTS, strict=True):
            _el(sensor, "jointvel", name=s, joint=j)
        for s, b in zip(
            INCLINOMETER_AXIS_SENSORS, (WEARER_UPPER_ARM_BODY, WEARER_FOREARM_BODY), strict=True
        ):
            _el(sensor, "framezaxis", name=s, objtype="body", objname=b)
    return ET.tostring(root, encoding="unicode")


def compile_model(spec: RaupexModelSpec, arm: Arm | None = None) -> mujoco.MjModel:
    """Compile :func:`build_mjcf` (raises mujoco's error with the MJCF problem on failure)."""
    return mujoco.MjModel.from_xml_string(build_mjcf(spec, arm))


def actuated_dof_indices(model: mujoco.MjModel) -> tuple[int, int]:
    """DOF addresses of the shoulder and elbow flexion joints in ``model``."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ACTUATED_JOINTS]
    return (int(model.jnt_dofadr[ids[0]]), int(model.jnt_dofadr[ids[1]]))
