"""MJCF of the Myoshirt worn by a person and of its testbench; plant parameters and gain design.

Sources of every number: assets/myoshirt/README.md.

Frame: x lateral (towards the elevation side), y anterior, z up. The gleno-humeral joint R is a
hinge about -y, so positive elevation theta swings the arm laterally up in the frontal plane
(paper Fig. 1), theta = 0 with the arm hanging.

The tendon is a spatial tendon from the upper-arm anchor U over the acromion anchor A down the
back to a site on the spool carriage. The carriage's slide joint is the cable wound onto the
spool [m]: winding lengthens the path, and the tendon's deadband spring (spring length
[0, rest]) pulls only when the path is longer than the rest length, so the tendon never pushes
and goes slack when the arm outruns the cable. Its viscous part (cuff, soft tissue, fibre) acts
only while taut and is applied by the device (``TENDON_DAMPING`` in the model's custom data),
because MuJoCo's own tendon damping would also act, and push, while slack. The rotor, gearbox
and spool inertia reflected to the cable is the slide joint's armature; Bowden-cable friction
is its frictionloss and damping, the frictionloss updated each tick by the device (Stribeck
and capstan effects).

The drive is modelled as the ESCON runs it: a current loop (``drive_current``, a first-order
lag), or a PI speed loop whose proportional part (``drive_speed``) and integral part
(``drive_speed_integral``, an integrator of the speed set point, i.e. a spool-angle set
point) both act inside MuJoCo's step on the true spool motion, like the drive's own 5.36 kHz
loop on its own encoder; the joint's ``actuatorfrcrange`` is the current limit on their sum.
Both stateful actuators act early (``actearly``): the force of a step uses the state at its end,
so the drive adds no step of delay to the control tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from sim.anthropometry import Arm, Person, arm_of
from sim.control.ga_estimator import (
    AnchorGeometry,
    GaEstimator,
    gravity_torque,
    lever_arm,
    solve_k_for_force,
)

# MJCF names, looked up once by the device.
SHOULDER_JOINT = "shoulder_elevation"
SPOOL_JOINT = "spool"
TENDON = "tendon"
TENDON_DAMPING = "tendon_damping"
DRIVE_CURRENT = "drive_current"
DRIVE_SPEED = "drive_speed"
DRIVE_SPEED_INTEGRAL = "drive_speed_integral"
HUMAN_SHOULDER = "human_shoulder"
SITE_U = "anchor_upper_arm"
SITE_A = "anchor_acromion"
SITE_SPOOL = "spool_exit"
CURRENT_GROUP = 1
SPEED_GROUP = 2

TIMESTEP_S = 0.001
"""Physics step [s], equal to the 1 kHz control tick: the fastest explicit mode (the speed
integral against the reflected inertia, about 126 rad/s) is resolved with omega dt ~ 0.13, the
proportional speed loop (251 rad/s) is integrated implicitly and the current loop exactly."""

SHOULDER_POS_M = (0.18, 0.0, 1.40)
"""World position of R [m]: a standing adult's shoulder height, for drawing only."""

TENDON_BEHIND_ARM_M = 0.045
"""Posterior offset of both anchors [m]: the tendon runs behind the arm (paper Fig. 1). Both
anchors share it, so the tendon's projection on the frontal plane is exactly eq. 5's geometry."""

SPOOL_OFFSET_M = (-0.02, -0.10, -0.25)
"""Spool exit relative to A [m]: the Bowden cable runs down the back to the drive."""

SHOULDER_DAMPING_NMS_RAD = 0.3
"""Passive viscosity of the shoulder [N m s/rad] (joint and soft tissue, stated estimate)."""

SHOULDER_RANGE_DEG = (-10.0, 175.0)

SIZING_PERSON = Person(1.87, 128.8, "male")
"""The 95th-percentile US male the suit is sized for (paper II-A, II-C)."""
SIZING_FORCE_N = 259.5
"""Full-support force at 90 deg for the sizing person (paper II-C)."""
CUFF_ABOVE_ELBOW_M = 0.05
"""The arm anchor sits about 5 cm above the medial epicondyle (paper II-B)."""
ACROMION_TILT_RAD = math.radians(15.0)
"""phi: R->A leans 15 deg from vertical towards the elevation side (stated estimate: the anchor
sits on top of the acromion, which lies superior and slightly lateral of the GH centre)."""


class PlantError(ValueError):
    """A plant parameter outside its physical range."""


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
        loss_factor_wearable: loss factor eta = c omega / k of cuff and soft tissue [-].
        loss_factor_testbench: loss factor of tendon fibre and sheath alone [-].
        loss_reference_hz: frequency at which the loss factors are taken [Hz].
        friction_coefficient: PTFE liner on the tendon, capstan mu [-].
        wrap_wearable_rad: total bend of the Bowden sheath on the wearer [rad].
        wrap_testbench_rad: total bend on the testbench [rad].
        identification_load_n: tension during the eq. 11 identification (0.5 kg) [N].
        stiction_n: eq. 11 static friction (at the identification load) [N].
        coulomb_n: eq. 11 kinetic offset (at the identification load) [N].
        stiction_speed_rad_s: eq. 11 speed below which the static level holds [rad/s].
        viscous_n_s_rad: eq. 11 viscous slope per spool speed [N s/rad].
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
    loss_factor_wearable: float = 0.1
    loss_factor_testbench: float = 0.03
    loss_reference_hz: float = 1.0
    friction_coefficient: float = 0.05
    wrap_wearable_rad: float = math.pi
    wrap_testbench_rad: float = math.pi
    identification_load_n: float = 0.5 * 9.81
    stiction_n: float = 20.0
    coulomb_n: float = 10.6
    stiction_speed_rad_s: float = 0.59
    viscous_n_s_rad: float = 0.93

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0.0):
                raise PlantError(f"{f.name} must be a finite number >= 0, got {value}")
        if not (0.0 < self.gear_efficiency <= 1.0):
            raise PlantError(f"gear_efficiency must be within (0, 1], got {self.gear_efficiency}")
        for name in ("gear_ratio", "spool_radius_m", "torque_constant_nm_a", "speed_bandwidth_hz"):
            if getattr(self, name) <= 0.0:
                raise PlantError(f"{name} must be > 0, got {getattr(self, name)}")

    @property
    def force_limit_n(self) -> float:
        """Largest tendon force the drive can produce [N]."""
        torque = self.current_limit_a * self.torque_constant_nm_a * self.gear_ratio
        return torque * self.gear_efficiency / self.spool_radius_m

    @property
    def reflected_mass_kg(self) -> float:
        """Rotor, gearbox and spool inertia seen at the cable [kg]."""
        r = self.spool_radius_m
        return (self.rotor_inertia_kgm2 * self.gear_ratio**2 + self.spool_inertia_kgm2) / (r * r)

    @property
    def spool_inertia_total_kgm2(self) -> float:
        """Rotor, gearbox and spool inertia at the spool shaft [kg m^2]."""
        return self.reflected_mass_kg * self.spool_radius_m**2

    @property
    def speed_gain(self) -> float:
        """Proportional speed-loop gain at the spool [N m s/rad]: J omega_b for the bandwidth."""
        return self.spool_inertia_total_kgm2 * 2.0 * math.pi * self.speed_bandwidth_hz

    @property
    def speed_integral_gain(self) -> float:
        """Integral speed-loop gain at the spool [N m/rad]: J omega_b^2 / 4.

        With the proportional gain J omega_b this puts both closed-loop poles at omega_b / 2
        (critically damped, no overshoot of the speed step) and the PI zero at omega_b / 4.
        """
        omega = 2.0 * math.pi * self.speed_bandwidth_hz
        return self.spool_inertia_total_kgm2 * omega * omega / 4.0

    @property
    def viscous_n_s_m(self) -> float:
        """Eq. 11's viscous slope per cable speed [N s/m]."""
        return self.viscous_n_s_rad / self.spool_radius_m

    def stiffness_n_m(self, variant: str) -> float:
        """Series stiffness of the force path [N/m]."""
        if variant == "wearable":
            return self.stiffness_wearable_n_m
        return self.stiffness_testbench_n_m

    def damping_n_s_m(self, variant: str) -> float:
        """Kelvin-Voigt damping c = eta k / omega_ref of the force path [N s/m]."""
        eta = self.loss_factor_wearable if variant == "wearable" else self.loss_factor_testbench
        return eta * self.stiffness_n_m(variant) / (2.0 * math.pi * self.loss_reference_hz)

    def capstan_factor(self, variant: str) -> float:
        """e^(mu wrap) - 1: sheath friction per newton of arm-side tension while winding [-].

        Winding, the drive side is the high-tension side: T_drive = T_arm e^(mu wrap).
        """
        wrap = self.wrap_wearable_rad if variant == "wearable" else self.wrap_testbench_rad
        return math.exp(self.friction_coefficient * wrap) - 1.0

    def capstan_factor_paying_out(self, variant: str) -> float:
        """1 - e^(-mu wrap): the same per newton of arm-side tension while paying out [-].

        Paying out, the arm side is the high-tension side: T_drive = T_arm e^(-mu wrap).
        """
        wrap = self.wrap_wearable_rad if variant == "wearable" else self.wrap_testbench_rad
        return 1.0 - math.exp(-self.friction_coefficient * wrap)

    def friction_base_n(self, variant: str) -> tuple[float, float]:
        """Tension-independent (static, kinetic) friction [N].

        Eq. 11 was identified at the 0.5 kg load, so its levels minus that load's capstan share
        are what the sheath costs without tension (preload, liner drag).
        """
        share = self.identification_load_n * self.capstan_factor(variant)
        return self.stiction_n - share, self.coulomb_n - share


def sizing_geometry() -> AnchorGeometry:
    """The harness sized for the 95th-percentile male, k solved so that 259.5 N holds.

    h is his upper-arm length minus 5 cm (cuff above the epicondyle), phi the stated 15 deg,
    and k the acromion distance at which full support at 90 deg needs 259.5 N (paper II-C).
    """
    arm = arm_of(SIZING_PERSON)
    h = arm.upper_arm.length_m - CUFF_ABOVE_ELBOW_M
    tau_g = gravity_torque(math.pi / 2, arm.mass_kg, arm.extended_com_m)
    k = solve_k_for_force(SIZING_FORCE_N, math.pi / 2, tau_g, h, ACROMION_TILT_RAD)
    return AnchorGeometry(h, k, ACROMION_TILT_RAD)


def wearer_geometry(arm: Arm, harness: AnchorGeometry) -> AnchorGeometry:
    """The harness (k, phi: one size) on a wearer whose cuff sits 5 cm above the elbow."""
    h = max(0.12, arm.upper_arm.length_m - CUFF_ABOVE_ELBOW_M)
    return AnchorGeometry(h, harness.k_m, harness.phi_rad)


# -- gain design -------------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignedGains:
    """Default controller gains and the plant numbers they follow from.

    Attributes:
        df_kp, df_ki: DF (and DFF) PI gains [N/N], [1/s].
        if_kp, if_ki: IF admittance gains [(rad/s)/(N m)], [(rad/s)/(N m s)].
        if_ks: IF velocity feed-forward K_s [-].
        resonance_wearable_hz, resonance_testbench_hz: drive/tendon resonance, far end held [Hz].
        df_phase_margin_deg: worst DF phase margin over both plants [deg].
        if_crossover_hz: IF outer-loop crossover on the testbench [Hz].
    """

    df_kp: float
    df_ki: float
    if_kp: float
    if_ki: float
    if_ks: float
    resonance_wearable_hz: float
    resonance_testbench_hz: float
    df_phase_margin_deg: float
    if_crossover_hz: float


DF_PHASE_MARGIN_DEG = 45.0
IF_DECADE = 10.0
DESIGN_RANGE_RAD = (math.radians(10.0), math.radians(90.0))
"""Eq. 18's movement range, over which K_s is averaged."""
DESIGN_SUPPORT = 0.7
"""The paper's support during the movement analysis (II-F)."""


def _force_path(plant: Plant, variant: str, dt_s: float, s: np.ndarray) -> np.ndarray:
    """Tendon force per drive force with the far end held, incl. loop delay and current loop."""
    m, b = plant.reflected_mass_kg, plant.viscous_n_s_m
    k, c = plant.stiffness_n_m(variant), plant.damping_n_s_m(variant)
    mechanics = (k + c * s) / (m * s * s + (b + c) * s + k)
    # Measure at the tick start, hold the command over the tick: half a period of delay.
    return mechanics * np.exp(-s * dt_s / 2.0) / (1.0 + s * plant.current_time_constant_s)


def _phase_margin_deg(loop: np.ndarray) -> float:
    """Smallest phase margin over every 0 dB crossing of ``loop`` [deg] (180 if none)."""
    magnitude = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    crossings = np.nonzero(np.diff(np.sign(magnitude - 1.0)))[0]
    return min((180.0 + math.degrees(phase[i]) for i in crossings), default=180.0)


def design_gains(
    plant: Plant,
    harness: AnchorGeometry,
    wearer: Arm,
    dt_s: float = TIMESTEP_S,
) -> DesignedGains:
    """Default gains of DF, DFF and IF from the plant, the same on the testbench and the wearer.

    DF/DFF (eq. 8-10): the PI zero I/P sits a decade below the lower (wearer's) drive/tendon
    resonance sqrt(k / m), so the integral costs little phase where the loop is delicate; P is
    the largest value (0.01 steps) that keeps a 45 deg phase margin on both plants (spool mass
    on the tendon's Kelvin-Voigt spring, eq. 11 viscous friction, half a tick of delay and the
    current loop; the far end held, since the arm reflected to the tendon is an order of
    magnitude heavier than the spool). DFF has DF's loop, so it gets DF's gains.

    IF (eq. 12-14): with the speed loop as a velocity source, the force loop's crossover is
    omega_c = k r P_IF (h sin rho); P_IF puts it a decade below the speed-loop bandwidth on the
    testbench (the stiffer plant, highest crossover). I_IF puts the PI zero a decade below
    omega_c, symmetric about the crossover in the speed-loop lag (symmetric optimum, about
    78 deg of phase margin). K_s is the spool speed per arm speed that keeps the force on its
    GA reference while the arm moves: the tendon path shortens by h sin(rho) per radian
    (d(l)/d(theta) = -h sin(rho), eq. 5) and the reference changes by dF_ga/d(theta), which
    the wearer's compliance turns into cable length, so K_s = (h sin(rho) + dF_ga/d(theta) /
    k) / r. The sum is nearly constant over eq. 18's 10..90 deg (the lever arm grows where the
    reference flattens), which is why one K_s serves; it is averaged there for ``wearer`` at
    the paper's 70 % support. ``harness`` gives the testbench's lever arm; the wearer's cuff
    follows ``wearer_geometry``.
    """
    w = np.logspace(-2.0, 4.0, 3000)
    s = 1j * w
    paths = [_force_path(plant, v, dt_s, s) for v in ("wearable", "testbench")]
    m = plant.reflected_mass_kg
    omega_wearable = math.sqrt(plant.stiffness_wearable_n_m / m)
    omega_testbench = math.sqrt(plant.stiffness_testbench_n_m / m)
    zero = omega_wearable / IF_DECADE
    df_kp, df_margin = 0.0, 180.0
    for kp in np.arange(0.01, 5.0, 0.01):
        margin = min(_phase_margin_deg((kp + kp * zero / s) * g) for g in paths)
        if margin < DF_PHASE_MARGIN_DEG:
            break
        df_kp, df_margin = float(round(kp, 2)), margin
    r = plant.spool_radius_m
    omega_c = 2.0 * math.pi * plant.speed_bandwidth_hz / IF_DECADE
    bench_arm = lever_arm(math.pi / 2, harness)
    if_kp = omega_c / (plant.stiffness_testbench_n_m * r * bench_arm)
    geometry = wearer_geometry(wearer, harness)
    ga = GaEstimator(wearer.mass_kg, wearer.extended_com_m, geometry, DESIGN_SUPPORT)
    step = 1e-4
    holding = []
    for theta in np.linspace(*DESIGN_RANGE_RAD, 81):
        slope = (ga.reference_force(theta + step) - ga.reference_force(theta - step)) / (2 * step)
        holding.append((lever_arm(theta, geometry) + slope / plant.stiffness_wearable_n_m) / r)
    return DesignedGains(
        df_kp=df_kp,
        df_ki=df_kp * zero,
        if_kp=if_kp,
        if_ki=if_kp * omega_c / IF_DECADE,
        if_ks=float(np.mean(holding)),
        resonance_wearable_hz=omega_wearable / (2.0 * math.pi),
        resonance_testbench_hz=omega_testbench / (2.0 * math.pi),
        df_phase_margin_deg=df_margin,
        if_crossover_hz=omega_c / (2.0 * math.pi),
    )


# -- MJCF --------------------------------------------------------------------------------------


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


def _anchor_a(geometry: AnchorGeometry) -> tuple[float, float, float]:
    rx, ry, rz = SHOULDER_POS_M
    return (
        rx + geometry.k_m * math.sin(geometry.phi_rad),
        ry - TENDON_BEHIND_ARM_M,
        rz + geometry.k_m * math.cos(geometry.phi_rad),
    )


def _spool_parts(
    plant: Plant, geometry: AnchorGeometry, variant: str, rest_m: float
) -> dict[str, str]:
    """Spool carriage body, tendon, custom data and drive actuators."""
    ax, ay, az = _anchor_a(geometry)
    ox, oy, oz = SPOOL_OFFSET_M
    norm = math.sqrt(ox * ox + oy * oy + oz * oz)
    # The slide axis points away from A so that winding lengthens the A-to-spool segment
    # one-for-one.
    axis = f"{ox / norm:.6f} {oy / norm:.6f} {oz / norm:.6f}"
    r = plant.spool_radius_m
    f_max = plant.force_limit_n
    v_max = plant.max_spool_speed_rad_s
    kv, ki = plant.speed_gain, plant.speed_integral_gain
    body = f"""
    <body name="spool_carriage" pos="{ax + ox:.5f} {ay + oy:.5f} {az + oz:.5f}">
      <joint name="{SPOOL_JOINT}" type="slide" axis="{axis}"
             armature="{plant.reflected_mass_kg:.5f}" damping="{plant.viscous_n_s_m:.4f}"
             frictionloss="{plant.stiction_n}" range="-0.5 1.5"
             actuatorfrclimited="true" actuatorfrcrange="{-f_max:.3f} {f_max:.3f}"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <geom type="cylinder" size="0.025 0.01" euler="90 0 0" rgba="0.2 0.2 0.25 1"
            contype="0" conaffinity="0" mass="0"/>
      <site name="{SITE_SPOOL}" pos="0 0 0" size="0.006"/>
    </body>"""
    tendon = f"""
  <tendon>
    <spatial name="{TENDON}" stiffness="{plant.stiffness_n_m(variant):.2f}"
             springlength="0 {rest_m:.6f}" width="0.002" rgba="0.95 0.55 0.1 1">
      <site site="{SITE_U}"/>
      <site site="{SITE_A}"/>
      <site site="{SITE_SPOOL}"/>
    </spatial>
  </tendon>
  <custom>
    <numeric name="{TENDON_DAMPING}" data="{plant.damping_n_s_m(variant):.4f}"/>
  </custom>"""
    actuators = f"""
    <general name="{DRIVE_CURRENT}" joint="{SPOOL_JOINT}" group="{CURRENT_GROUP}"
             dyntype="filterexact" dynprm="{plant.current_time_constant_s}" actearly="true" gainprm="1"
             forcelimited="true" forcerange="{-f_max:.3f} {f_max:.3f}"
             ctrllimited="true" ctrlrange="{-f_max:.3f} {f_max:.3f}"/>
    <general name="{DRIVE_SPEED}" joint="{SPOOL_JOINT}" group="{SPEED_GROUP}"
             gear="{1.0 / r:.6f}" gainprm="{kv:.6f}" biastype="affine" biasprm="0 0 {-kv:.6f}"
             ctrllimited="true" ctrlrange="{-v_max} {v_max}"/>
    <general name="{DRIVE_SPEED_INTEGRAL}" joint="{SPOOL_JOINT}" group="{SPEED_GROUP}"
             gear="{1.0 / r:.6f}" dyntype="integrator" actearly="true" gainprm="{ki:.6f}"
             biastype="affine" biasprm="0 {-ki:.6f} 0" ctrllimited="true" ctrlrange="{-v_max} {v_max}"/>"""
    return {"body": body, "tendon": tendon, "actuators": actuators}


def _spool_segment_m() -> float:
    return math.sqrt(sum(c * c for c in SPOOL_OFFSET_M))


def _header(model: str) -> str:
    return f"""<mujoco model="{model}">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="800" offheight="600"/></visual>
  <default><site rgba="0.9 0.2 0.2 1" size="0.008"/></default>"""


SCENE_PARTS = """
    <light pos="0 -1.5 3" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>"""


def wearable_xml(arm: Arm, geometry: AnchorGeometry, plant: Plant, scene: bool = True) -> str:
    """The suit on a person with segments ``arm`` (the true body, not the estimate).

    The rest length is the path with the arm hanging and nothing wound; the device winds the
    spool at reset so the tendon is just taut at the start posture. ``scene`` adds light and floor.
    """
    rx, ry, rz = SHOULDER_POS_M
    ua, fa, hd = arm.upper_arm, arm.forearm, arm.hand
    y = -TENDON_BEHIND_ARM_M
    ax, ay, az = _anchor_a(geometry)
    h, k, phi = geometry.h_m, geometry.k_m, geometry.phi_rad
    ell0 = math.sqrt(k * k + h * h - 2 * k * h * math.cos(math.pi - phi))
    parts = _spool_parts(plant, geometry, "wearable", ell0 + _spool_segment_m())
    lo, hi = SHOULDER_RANGE_DEG
    return f"""{_header("myoshirt")}
  <worldbody>{SCENE_PARTS if scene else ""}
    <body name="thorax" pos="0 0 0">
      <geom name="torso" type="box" pos="0 0 {rz - 0.25:.3f}" size="0.16 0.10 0.26"
            rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="pelvis" type="box" pos="0 0 {rz - 0.62:.3f}" size="0.15 0.09 0.12"
            rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="neck" type="capsule" fromto="0 0 {rz:.3f} 0 0 {rz + 0.16:.3f}" size="0.045"
            rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0"/>
      <geom name="head" type="sphere" pos="0 0 {rz + 0.25:.3f}" size="0.1" rgba="0.9 0.8 0.7 1"
            contype="0" conaffinity="0"/>
      <site name="{SITE_A}" pos="{ax:.5f} {ay:.5f} {az:.5f}"/>
      <body name="upper_arm" pos="{rx} {ry} {rz}">
        <joint name="{SHOULDER_JOINT}" type="hinge" axis="0 -1 0" range="{lo} {hi}"
               damping="{SHOULDER_DAMPING_NMS_RAD}"/>
        {_inertial(ua.com_m, ua.mass_kg, ua.inertia_kgm2)}
        {_capsule("upper_arm_geom", ua.length_m, 0.045, "0.9 0.8 0.7 1")}
        <geom name="cuff" type="cylinder" pos="0 0 {-h:.4f}" size="0.052 0.03" rgba="0.2 0.3 0.5 1"
              contype="0" conaffinity="0" mass="0"/>
        <site name="{SITE_U}" pos="0 {y:.4f} {-h:.5f}"/>
        <body name="forearm" pos="0 0 {-ua.length_m:.5f}">
          {_inertial(fa.com_m, fa.mass_kg, fa.inertia_kgm2)}
          {_capsule("forearm_geom", fa.length_m, 0.035, "0.9 0.8 0.7 1")}
          <body name="hand" pos="0 0 {-fa.length_m:.5f}">
            {_inertial(hd.com_m, hd.mass_kg, hd.inertia_kgm2)}
            {_capsule("hand_geom", hd.length_m, 0.03, "0.9 0.8 0.7 1")}
          </body>
        </body>
      </body>
    </body>{parts["body"]}
  </worldbody>{parts["tendon"]}
  <actuator>{parts["actuators"]}
    <motor name="{HUMAN_SHOULDER}" joint="{SHOULDER_JOINT}" gear="1"
           ctrllimited="true" ctrlrange="-80 80"/>
  </actuator>
</mujoco>
"""


def testbench_xml(geometry: AnchorGeometry, plant: Plant, scene: bool = True) -> str:
    """The actuation with both anchors on a rigid frame and the tendon tethered (paper II-E).

    U sits where it would be at theta = 90 deg, so the tendon's direction and the lever arm
    used by IF are those of the wearable at the elevation the suit is sized for. The rest
    length is the tethered path with nothing wound: taut, without force, at reset.
    """
    rx, ry, rz = SHOULDER_POS_M
    y = -TENDON_BEHIND_ARM_M
    anchor_a = _anchor_a(geometry)
    anchor_u = (rx + geometry.h_m, ry + y, rz)
    rest = math.dist(anchor_a, anchor_u) + _spool_segment_m()
    parts = _spool_parts(plant, geometry, "testbench", rest)
    ax, ay, az = anchor_a
    ux, uy, uz = anchor_u
    return f"""{_header("myoshirt_testbench")}
  <worldbody>{SCENE_PARTS if scene else ""}
    <body name="frame" pos="0 0 0">
      <geom name="frame_post" type="box" pos="{rx:.3f} {ry + y - 0.02:.3f} {rz - 0.3:.3f}"
            size="0.02 0.02 0.45" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <geom name="frame_beam" type="box" pos="{rx + 0.12:.3f} {ry + y - 0.02:.3f} {rz:.3f}"
            size="0.16 0.02 0.02" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <site name="{SITE_A}" pos="{ax:.5f} {ay:.5f} {az:.5f}"/>
      <site name="{SITE_U}" pos="{ux:.5f} {uy:.5f} {uz:.5f}"/>
    </body>{parts["body"]}
  </worldbody>{parts["tendon"]}
  <actuator>{parts["actuators"]}
  </actuator>
</mujoco>
"""


# -- asset files -------------------------------------------------------------------------------

ASSET_DIR = Path(__file__).resolve().parents[2] / "assets" / "myoshirt"


def asset_texts() -> dict[str, str]:
    """The generated files of assets/myoshirt: default wearer, testbench and a scene.

    The default wearer is ``PatientProfile()``'s anthropometric arm; ``scene.xml`` includes
    ``myoshirt.xml`` and adds light and floor, the layout MuJoCo model collections use.
    """
    from sim.patient import PatientProfile

    plant = Plant()
    harness = sizing_geometry()
    arm = arm_of(PatientProfile().person)
    scene = f"""<mujoco model="myoshirt scene">
  <include file="myoshirt.xml"/>
  <worldbody>{SCENE_PARTS}
  </worldbody>
</mujoco>
"""
    return {
        "myoshirt.xml": wearable_xml(arm, wearer_geometry(arm, harness), plant, scene=False),
        "testbench.xml": testbench_xml(harness, plant),
        "scene.xml": scene,
    }


def write_assets(directory: Path = ASSET_DIR) -> list[Path]:
    """Write ``asset_texts()`` into ``directory``; returns the paths written."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in asset_texts().items():
        path = directory / name
        path.write_text(text)
        written.append(path)
    return written


def main() -> None:
    """Regenerate assets/myoshirt/*.xml from this module."""
    for path in write_assets():
        print(path)


if __name__ == "__main__":
    main()
