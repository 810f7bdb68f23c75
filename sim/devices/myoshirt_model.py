"""MJCF of the Myoshirt worn by a person, and of its testbench (assets/myoshirt/README.md).

Frame: x lateral (towards the elevation side), y anterior, z up. The gleno-humeral joint R is a
hinge about -y, so positive elevation theta swings the arm laterally up in the frontal plane
(paper Fig. 1), theta = 0 with the arm hanging.

The tendon is a spatial tendon from the upper-arm anchor U over the acromion anchor A down the
back to a site on the spool carriage. The carriage's slide joint is the cable wound onto the
spool [m]: winding lengthens the path, and the tendon's deadband spring (spring length
[0, rest]) pulls only when the path is longer than the rest length, so the tendon never pushes
and goes slack when the arm outruns the cable. The rotor, gearbox and spool inertia reflected to
the cable is the slide joint's armature; Bowden-cable friction is its frictionloss and damping,
updated each tick by the device (Stribeck and capstan effects, sim/devices/myoshirt.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.anthropometry import Arm
from sim.control.ga_estimator import AnchorGeometry

# MJCF names, looked up once by the device.
SHOULDER_JOINT = "shoulder_elevation"
SPOOL_JOINT = "spool"
TENDON = "tendon"
DRIVE_CURRENT = "drive_current"
DRIVE_SPEED = "drive_speed"
HUMAN_SHOULDER = "human_shoulder"
SITE_U = "anchor_upper_arm"
SITE_A = "anchor_acromion"
SITE_SPOOL = "spool_exit"
CURRENT_GROUP = 1
SPEED_GROUP = 2

SHOULDER_POS_M = (0.18, 0.0, 1.40)
"""World position of R [m]: a standing adult's shoulder height, for drawing only."""

TENDON_BEHIND_ARM_M = 0.045
"""Posterior offset of both anchors [m]: the tendon runs behind the arm (paper Fig. 1). Both
anchors share it, so the tendon's projection on the frontal plane is exactly eq. 5's geometry."""


@dataclass(frozen=True)
class Plant:
    """Actuation parameters (sources in assets/myoshirt/README.md).

    Attributes:
        gear_ratio: planetary gearbox ratio [-].
        gear_efficiency: [-].
        spool_radius_m: [m].
        torque_constant_nm_a: motor K_t [N m/A].
        current_limit_a: drive current limit [A].
        rotor_inertia_kgm2: rotor plus gearbox input [kg m^2].
        spool_inertia_kgm2: spool at the output [kg m^2].
        max_spool_speed_rad_s: speed-loop limit at the spool [rad/s].
        current_time_constant_s: closed current loop (53.6 kHz ESCON loop, L/R limited) [s].
        speed_bandwidth_hz: closed speed loop (5.36 kHz ESCON loop) [Hz].
        stiffness_wearable_n_m: tendon + Bowden + cuff + soft tissue in series [N/m].
        stiffness_testbench_n_m: tendon + Bowden, anchors on the rigid frame [N/m].
        friction_coefficient: PTFE liner on the tendon, capstan mu [-].
        wrap_wearable_rad: total bend of the Bowden sheath on the wearer [rad].
        wrap_testbench_rad: total bend on the testbench [rad].
        identification_load_n: tension during the eq. 11 identification (0.5 kg) [N].
    """

    gear_ratio: float = 26.0
    gear_efficiency: float = 0.81
    spool_radius_m: float = 0.015
    torque_constant_nm_a: float = 0.0369
    current_limit_a: float = 5.0
    rotor_inertia_kgm2: float = 4.9e-6
    spool_inertia_kgm2: float = 2.3e-6
    max_spool_speed_rad_s: float = 32.0
    current_time_constant_s: float = 0.0003
    speed_bandwidth_hz: float = 40.0
    stiffness_wearable_n_m: float = 3950.0
    stiffness_testbench_n_m: float = 18750.0
    friction_coefficient: float = 0.05
    wrap_wearable_rad: float = math.pi
    wrap_testbench_rad: float = math.pi
    identification_load_n: float = 0.5 * 9.81

    @property
    def force_limit_n(self) -> float:
        """Largest tendon force the drive can produce [N]."""
        return (
            self.current_limit_a * self.torque_constant_nm_a * self.gear_ratio * self.gear_efficiency
        ) / self.spool_radius_m

    @property
    def reflected_mass_kg(self) -> float:
        """Rotor, gearbox and spool inertia seen at the cable [kg]."""
        r = self.spool_radius_m
        return (self.rotor_inertia_kgm2 * self.gear_ratio**2 + self.spool_inertia_kgm2) / (r * r)

    @property
    def speed_gain(self) -> float:
        """Proportional speed-loop gain at the spool [N m s/rad] for the closed-loop bandwidth."""
        omega = 2.0 * math.pi * self.speed_bandwidth_hz
        return self.reflected_mass_kg * omega * self.spool_radius_m**2


SHOULDER_DAMPING_NMS_RAD = 0.3
"""Passive viscosity of the shoulder [N m s/rad] (joint and soft tissue, stated estimate)."""

SHOULDER_RANGE_DEG = (-10.0, 175.0)


def _capsule(name: str, length_m: float, radius_m: float, rgba: str) -> str:
    return (
        f'<geom name="{name}" type="capsule" fromto="0 0 0 0 0 {-length_m:.5f}" '
        f'size="{radius_m:.4f}" rgba="{rgba}" contype="0" conaffinity="0" mass="0"/>'
    )


def _inertial(com_m: float, mass_kg: float, inertia: tuple[float, float, float]) -> str:
    sag, trans, lon = inertia
    # Sagittal axis is y (flexion), transverse x, longitudinal z for a hanging segment.
    return (
        f'<inertial pos="0 0 {-com_m:.5f}" mass="{mass_kg:.5f}" '
        f'diaginertia="{trans:.6g} {sag:.6g} {lon:.6g}"/>'
    )


def _spool_parts(plant: Plant, anchor_a: tuple[float, float, float], stiffness: float, rest_m: float) -> tuple[str, str, str]:
    """Spool carriage body, tendon and drive actuators."""
    ax, ay, az = anchor_a
    # The carriage sits down the back; its slide axis points away from A so that winding
    # lengthens the A-to-spool segment one-for-one.
    sx, sy, sz = ax - 0.02, ay - 0.10, az - 0.25
    dx, dy, dz = sx - ax, sy - ay, sz - az
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    axis = f"{dx / norm:.6f} {dy / norm:.6f} {dz / norm:.6f}"
    r = plant.spool_radius_m
    viscous = 0.93 / r  # eq. 11's 0.93 N s per (rad/s of spool) expressed per (m/s of cable)
    body = f"""
    <body name="spool_carriage" pos="{sx:.5f} {sy:.5f} {sz:.5f}">
      <joint name="{SPOOL_JOINT}" type="slide" axis="{axis}" armature="{plant.reflected_mass_kg:.5f}"
             damping="{viscous:.4f}" frictionloss="20" limited="true" range="-0.5 1.5"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <geom type="cylinder" size="0.025 0.01" euler="90 0 0" rgba="0.2 0.2 0.25 1" contype="0" conaffinity="0" mass="0"/>
      <site name="{SITE_SPOOL}" pos="0 0 0" size="0.006"/>
    </body>"""
    tendon = f"""
  <tendon>
    <spatial name="{TENDON}" stiffness="{stiffness:.2f}" springlength="0 {rest_m:.6f}" width="0.002" rgba="0.95 0.55 0.1 1">
      <site site="{SITE_U}"/>
      <site site="{SITE_A}"/>
      <site site="{SITE_SPOOL}"/>
    </spatial>
  </tendon>"""
    f_max = plant.force_limit_n
    kv = plant.speed_gain
    tau_limit = f_max * r
    actuators = f"""
    <general name="{DRIVE_CURRENT}" joint="{SPOOL_JOINT}" group="{CURRENT_GROUP}" dyntype="filterexact"
             dynprm="{plant.current_time_constant_s}" gainprm="1" forcelimited="true" forcerange="{-f_max:.3f} {f_max:.3f}"
             ctrllimited="true" ctrlrange="{-f_max:.3f} {f_max:.3f}"/>
    <general name="{DRIVE_SPEED}" joint="{SPOOL_JOINT}" group="{SPEED_GROUP}" gear="{1.0 / r:.6f}"
             gainprm="{kv:.6f}" biasprm="0 0 {-kv:.6f}" forcelimited="true" forcerange="{-tau_limit:.4f} {tau_limit:.4f}"
             ctrllimited="true" ctrlrange="{-plant.max_spool_speed_rad_s} {plant.max_spool_speed_rad_s}"/>"""
    return body, tendon, actuators


def _spool_rest_length(anchor_a: tuple[float, float, float], first_segment_m: float) -> float:
    ax, ay, az = anchor_a
    back = math.sqrt(0.02**2 + 0.10**2 + 0.25**2)
    return first_segment_m + back


def wearable_xml(arm: Arm, geometry: AnchorGeometry, plant: Plant) -> str:
    """The suit on a person with segments ``arm`` (the true body, not the estimate)."""
    rx, ry, rz = SHOULDER_POS_M
    ua, fa, hd = arm.upper_arm, arm.forearm, arm.hand
    y = -TENDON_BEHIND_ARM_M
    anchor_a = (
        rx + geometry.k_m * math.sin(geometry.phi_rad),
        ry + y,
        rz + geometry.k_m * math.cos(geometry.phi_rad),
    )
    # Rest length: taut, without force, with the arm hanging and nothing wound.
    ell0 = math.sqrt(geometry.k_m**2 + geometry.h_m**2 - 2 * geometry.k_m * geometry.h_m * math.cos(math.pi - geometry.phi_rad))
    rest = _spool_rest_length(anchor_a, ell0)
    body, tendon, actuators = _spool_parts(plant, anchor_a, plant.stiffness_wearable_n_m, rest)
    lo, hi = SHOULDER_RANGE_DEG
    return f"""<mujoco model="myoshirt">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="800" offheight="600"/></visual>
  <default><site rgba="0.9 0.2 0.2 1" size="0.008"/></default>
  <worldbody>
    <light pos="0 -1.5 3" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
    <body name="thorax" pos="0 0 0">
      <geom name="torso" type="box" pos="0 0 {rz - 0.25:.3f}" size="0.16 0.10 0.26" rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="pelvis" type="box" pos="0 0 {rz - 0.62:.3f}" size="0.15 0.09 0.12" rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="head" type="sphere" pos="0 0 {rz + 0.25:.3f}" size="0.1" rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0"/>
      <site name="{SITE_A}" pos="{anchor_a[0]:.5f} {anchor_a[1]:.5f} {anchor_a[2]:.5f}"/>
      <body name="upper_arm" pos="{rx} {ry} {rz}">
        <joint name="{SHOULDER_JOINT}" type="hinge" axis="0 -1 0" range="{lo} {hi}" damping="{SHOULDER_DAMPING_NMS_RAD}"/>
        {_inertial(ua.com_m, ua.mass_kg, ua.inertia_kgm2)}
        {_capsule("upper_arm_geom", ua.length_m, 0.045, "0.9 0.8 0.7 1")}
        <geom name="cuff" type="cylinder" pos="0 0 {-geometry.h_m:.4f}" size="0.052 0.03" rgba="0.2 0.3 0.5 1" contype="0" conaffinity="0" mass="0"/>
        <site name="{SITE_U}" pos="0 {y:.4f} {-geometry.h_m:.5f}"/>
        <body name="forearm" pos="0 0 {-ua.length_m:.5f}">
          {_inertial(fa.com_m, fa.mass_kg, fa.inertia_kgm2)}
          {_capsule("forearm_geom", fa.length_m, 0.035, "0.9 0.8 0.7 1")}
          <body name="hand" pos="0 0 {-fa.length_m:.5f}">
            {_inertial(hd.com_m, hd.mass_kg, hd.inertia_kgm2)}
            {_capsule("hand_geom", hd.length_m, 0.03, "0.9 0.8 0.7 1")}
          </body>
        </body>
      </body>
    </body>{body}
  </worldbody>{tendon}
  <actuator>{actuators}
    <motor name="{HUMAN_SHOULDER}" joint="{SHOULDER_JOINT}" gear="1" ctrllimited="true" ctrlrange="-80 80"/>
  </actuator>
</mujoco>
"""


def testbench_xml(geometry: AnchorGeometry, plant: Plant) -> str:
    """The actuation with both anchors on a rigid frame and the tendon tethered (paper II-E).

    U sits where it would be at theta = 90 deg, so the tendon's direction and the lever arm
    used by IF are those of the wearable at the elevation the suit is sized for.
    """
    rx, ry, rz = SHOULDER_POS_M
    y = -TENDON_BEHIND_ARM_M
    anchor_a = (rx + geometry.k_m * math.sin(geometry.phi_rad), ry + y, rz + geometry.k_m * math.cos(geometry.phi_rad))
    anchor_u = (rx + geometry.h_m, ry + y, rz)
    seg = math.dist(anchor_a, anchor_u)
    rest = _spool_rest_length(anchor_a, seg)
    body, tendon, actuators = _spool_parts(plant, anchor_a, plant.stiffness_testbench_n_m, rest)
    return f"""<mujoco model="myoshirt_testbench">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="800" offheight="600"/></visual>
  <default><site rgba="0.9 0.2 0.2 1" size="0.008"/></default>
  <worldbody>
    <light pos="0 -1.5 3" dir="0 0.5 -1"/>
    <body name="frame" pos="0 0 0">
      <geom name="frame_post" type="box" pos="{rx:.3f} {ry + y - 0.02:.3f} {rz - 0.3:.3f}" size="0.02 0.02 0.45" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <geom name="frame_beam" type="box" pos="{rx + 0.12:.3f} {ry + y - 0.02:.3f} {rz:.3f}" size="0.16 0.02 0.02" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <site name="{SITE_A}" pos="{anchor_a[0]:.5f} {anchor_a[1]:.5f} {anchor_a[2]:.5f}"/>
      <site name="{SITE_U}" pos="{anchor_u[0]:.5f} {anchor_u[1]:.5f} {anchor_u[2]:.5f}"/>
    </body>{body}
  </worldbody>{tendon}
  <actuator>{actuators}
  </actuator>
</mujoco>
"""
