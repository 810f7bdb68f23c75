"""Gravity-assistance (GA) estimator of the Myoshirt, paper 000 eq. 1-6.

Plane geometry (paper Fig. 1): R is the gleno-humeral centre of rotation, A the acromion anchor at
distance k from R, U the upper-arm anchor at distance h from R, and the tendon of length l runs
from A to U behind the arm. theta is the arm elevation (0 = arm hanging). With the convention used
throughout this project, A lies above R, tilted by phi towards the side the arm elevates, so the
angle A-R-U is pi - theta - phi, which is eq. 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.anthropometry import GRAVITY_M_S2


class GeometryError(ValueError):
    """Anchor geometry that cannot produce an assistive torque."""


@dataclass(frozen=True)
class AnchorGeometry:
    """Anchor distances of the exosuit.

    Attributes:
        h_m: R to upper-arm anchor U [m].
        k_m: R to acromion anchor A [m].
        phi_rad: tilt of R->A from vertical towards the elevation side [rad].
    """

    h_m: float
    k_m: float
    phi_rad: float

    def __post_init__(self) -> None:
        if not (0.05 <= self.h_m <= 0.6):
            raise GeometryError(f"h_m must be within 0.05..0.6 m, got {self.h_m}")
        if not (0.01 <= self.k_m <= 0.3):
            raise GeometryError(f"k_m must be within 0.01..0.3 m, got {self.k_m}")
        if not (-math.pi / 2 < self.phi_rad < math.pi / 2):
            raise GeometryError(f"phi_rad must be within (-pi/2, pi/2), got {self.phi_rad}")


def gravity_torque(theta_rad: float, arm_mass_kg: float, arm_com_m: float) -> float:
    """Shoulder torque of the extended arm's weight, eq. 1 [N m]."""
    return arm_mass_kg * GRAVITY_M_S2 * arm_com_m * math.sin(theta_rad)


def tendon_length(theta_rad: float, geometry: AnchorGeometry) -> float:
    """Effective tendon length l between A and U, eq. 5 [m]."""
    h, k = geometry.h_m, geometry.k_m
    return math.sqrt(k * k + h * h - 2.0 * k * h * math.cos(math.pi - theta_rad - geometry.phi_rad))


def tendon_angle(theta_rad: float, geometry: AnchorGeometry) -> float:
    """Angle rho at U between the tendon and U->R, eq. 4 [rad]."""
    h, k = geometry.h_m, geometry.k_m
    ell = tendon_length(theta_rad, geometry)
    cos_rho = (ell * ell - k * k + h * h) / (2.0 * ell * h)
    return math.acos(max(-1.0, min(1.0, cos_rho)))


def lever_arm(theta_rad: float, geometry: AnchorGeometry) -> float:
    """Moment arm h sin(rho) of the tendon force about R, eq. 3 [m]."""
    return geometry.h_m * math.sin(tendon_angle(theta_rad, geometry))


MIN_MOMENT_ARM_M = 1e-3
"""Floor of the moment arm in eq. 6 [m], so the estimate stays finite where it vanishes."""


def assistive_force(
    theta_rad: float, tau_g_nm: float, tau_b_nm: float, geometry: AnchorGeometry
) -> float:
    """Tendon force that supplies tau_g - tau_b about R, eq. 6 [N].

    Written as (tau_g - tau_b) / (h sin rho), which is eq. 6 with eq. 4 substituted. Where the
    moment arm vanishes a force is only ever asked for a positive torque, and the moment arm is
    floored at 1 mm so the estimate stays finite (the controller's force limit and the safety
    supervisor bound it further).
    """
    moment_arm = max(lever_arm(theta_rad, geometry), MIN_MOMENT_ARM_M)
    return max(0.0, tau_g_nm - tau_b_nm) / moment_arm


@dataclass(frozen=True)
class GaEstimator:
    """Reference force for a support fraction of the gravity torque (paper II-C, II-F).

    Attributes:
        arm_mass_kg: estimated arm mass m_arm [kg] (anthropometry).
        arm_com_m: estimated CoM distance l_arm of the extended arm [m].
        geometry: anchor geometry.
        support_fraction: share of tau_g the suit supplies, 0..1 (0.7 in the paper's II-F).
    """

    arm_mass_kg: float
    arm_com_m: float
    geometry: AnchorGeometry
    support_fraction: float = 0.7

    def __post_init__(self) -> None:
        if not (0.0 <= self.support_fraction <= 1.0):
            raise GeometryError(
                f"support_fraction must be within 0..1, got {self.support_fraction}"
            )

    def reference_force(self, theta_rad: float) -> float:
        """F_ga for measured elevation ``theta_rad`` [N]; the wearer supplies the rest."""
        return self.reference(theta_rad)[0]

    def reference(self, theta_rad: float) -> tuple[float, float]:
        """(F_ga [N], moment arm h sin(rho) [m]) at ``theta_rad``, eq. 1-6 in one pass.

        tau_b = (1 - support) tau_g, so tau_g - tau_b = support * tau_g (eq. 2, 6).
        """
        tau_g = gravity_torque(theta_rad, self.arm_mass_kg, self.arm_com_m)
        moment_arm = lever_arm(theta_rad, self.geometry)
        force = max(0.0, self.support_fraction * tau_g) / max(moment_arm, MIN_MOMENT_ARM_M)
        return force, moment_arm


def solve_k_for_force(
    force_n: float, theta_rad: float, tau_g_nm: float, h_m: float, phi_rad: float
) -> float:
    """The acromion distance k that makes full support at ``theta_rad`` need ``force_n`` [m].

    Used once to size the harness so that the paper's 259.5 N at 90 deg holds; bisection on k,
    since the moment arm grows monotonically with k in the harness's range.
    """
    target_arm = tau_g_nm / force_n
    lo, hi = 0.01, 0.3
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        arm = lever_arm(theta_rad, AnchorGeometry(h_m, mid, phi_rad))
        if arm < target_arm:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
