"""Segment parameters of the human arm from height, body mass and sex.

Source: P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters",
J. Biomech. 29(9), 1996, Table 4 (segment mass [% body mass], length [mm] of the reference
subject, CoM position [% of length from the proximal end], radii of gyration [% of length]).
The upper arm runs from the shoulder joint centre to the elbow joint centre, the forearm from the
elbow to the wrist joint centre, the hand from the wrist to the third metacarpale (MET3).

Segment lengths are scaled by stature relative to de Leva's reference subject (1741 mm male,
1735 mm female); masses scale with body mass. This is the same table that feeds the Myoshirt's
gravity-assistance estimator, so "estimator" and "body" only differ by the configurable error of
the simulated wearer (`sim.patient`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Sex = Literal["male", "female"]
SEXES: tuple[Sex, ...] = ("male", "female")

GRAVITY_M_S2 = 9.81

_REFERENCE_STATURE_MM: dict[Sex, float] = {"male": 1741.0, "female": 1735.0}


@dataclass(frozen=True)
class _DeLevaRow:
    mass_pct: float
    length_mm: float
    com_pct: float
    r_sagittal_pct: float
    r_transverse_pct: float
    r_longitudinal_pct: float


# de Leva 1996, Table 4.
_DE_LEVA: dict[Sex, dict[str, _DeLevaRow]] = {
    "male": {
        "upper_arm": _DeLevaRow(2.71, 281.7, 57.72, 28.5, 26.9, 15.8),
        "forearm": _DeLevaRow(1.62, 268.9, 45.74, 27.6, 26.5, 12.1),
        "hand": _DeLevaRow(0.61, 86.2, 79.00, 62.8, 51.3, 40.1),
    },
    "female": {
        "upper_arm": _DeLevaRow(2.55, 275.1, 57.54, 27.8, 26.0, 14.8),
        "forearm": _DeLevaRow(1.38, 264.3, 45.59, 26.1, 25.7, 9.4),
        "hand": _DeLevaRow(0.56, 78.0, 74.74, 53.1, 45.4, 33.5),
    },
}


class AnthropometryError(ValueError):
    """A person's description is outside what the segment tables can describe."""


@dataclass(frozen=True)
class Person:
    """The body a segment table is evaluated for.

    Attributes:
        height_m: stature [m], 1.0..2.3.
        mass_kg: body mass [kg], 20..250.
        sex: "male" or "female" (selects de Leva's column).
    """

    height_m: float
    mass_kg: float
    sex: Sex

    def __post_init__(self) -> None:
        if self.sex not in SEXES:
            raise AnthropometryError(f"sex must be one of {SEXES}, got {self.sex!r}")
        if not (math.isfinite(self.height_m) and 1.0 <= self.height_m <= 2.3):
            raise AnthropometryError(f"height_m must be within 1.0..2.3 m, got {self.height_m}")
        if not (math.isfinite(self.mass_kg) and 20.0 <= self.mass_kg <= 250.0):
            raise AnthropometryError(f"mass_kg must be within 20..250 kg, got {self.mass_kg}")


@dataclass(frozen=True)
class Segment:
    """One rigid body segment.

    Attributes:
        mass_kg: [kg].
        length_m: proximal to distal joint centre [m].
        com_m: centre of mass, distance from the proximal joint centre along the long axis [m].
        inertia_kgm2: principal moments about the CoM [kg m^2] as (sagittal, transverse,
            longitudinal) axes.
    """

    mass_kg: float
    length_m: float
    com_m: float
    inertia_kgm2: tuple[float, float, float]


@dataclass(frozen=True)
class Arm:
    """Upper arm, forearm and hand of one side."""

    upper_arm: Segment
    forearm: Segment
    hand: Segment

    @property
    def mass_kg(self) -> float:
        """Mass of the whole arm [kg]."""
        return self.upper_arm.mass_kg + self.forearm.mass_kg + self.hand.mass_kg

    @property
    def extended_com_m(self) -> float:
        """Distance of the extended arm's CoM from the shoulder joint centre [m] (l_arm, eq. 1)."""
        ua, fa, hd = self.upper_arm, self.forearm, self.hand
        moment = (
            ua.mass_kg * ua.com_m
            + fa.mass_kg * (ua.length_m + fa.com_m)
            + hd.mass_kg * (ua.length_m + fa.length_m + hd.com_m)
        )
        return moment / self.mass_kg

    @property
    def extended_inertia_about_shoulder_kgm2(self) -> float:
        """Moment of inertia of the extended arm about a shoulder axis normal to it [kg m^2]."""
        ua, fa, hd = self.upper_arm, self.forearm, self.hand
        offsets = (ua.com_m, ua.length_m + fa.com_m, ua.length_m + fa.length_m + hd.com_m)
        return sum(
            s.mass_kg * d * d + s.inertia_kgm2[0]
            for s, d in zip((ua, fa, hd), offsets, strict=True)
        )


def _segment(row: _DeLevaRow, person: Person) -> Segment:
    scale = person.height_m * 1000.0 / _REFERENCE_STATURE_MM[person.sex]
    length_m = row.length_mm / 1000.0 * scale
    mass_kg = row.mass_pct / 100.0 * person.mass_kg

    def moment(r_pct: float) -> float:
        return mass_kg * (r_pct / 100.0 * length_m) ** 2

    return Segment(
        mass_kg=mass_kg,
        length_m=length_m,
        com_m=row.com_pct / 100.0 * length_m,
        inertia_kgm2=(
            moment(row.r_sagittal_pct),
            moment(row.r_transverse_pct),
            moment(row.r_longitudinal_pct),
        ),
    )


def arm_of(person: Person) -> Arm:
    """The arm segments of ``person`` from de Leva's table."""
    table = _DE_LEVA[person.sex]
    return Arm(
        upper_arm=_segment(table["upper_arm"], person),
        forearm=_segment(table["forearm"], person),
        hand=_segment(table["hand"], person),
    )


def scaled_arm(arm: Arm, mass_factor: float, length_factor: float) -> Arm:
    """``arm`` with every mass scaled by ``mass_factor`` and every length by ``length_factor``.

    Used to make a simulated body that differs from the anthropometric estimate.
    """

    def scale(s: Segment) -> Segment:
        inertia_factor = mass_factor * length_factor**2
        return Segment(
            mass_kg=s.mass_kg * mass_factor,
            length_m=s.length_m * length_factor,
            com_m=s.com_m * length_factor,
            inertia_kgm2=tuple(i * inertia_factor for i in s.inertia_kgm2),  # type: ignore[arg-type]
        )

    return Arm(scale(arm.upper_arm), scale(arm.forearm), scale(arm.hand))
