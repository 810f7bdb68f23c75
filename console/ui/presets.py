"""Patient presets offered by the console, each with where its numbers come from.

Sources:
- [M] Georgarakis et al., Myoshirt, BioRob 2020: sec. II-A, the 95th-percentile US-American
  male (128.8 kg, 1.87 m) the suit is sized for; sec. II-F, five participants weighing
  53..80 kg and 1.60..1.90 m tall, one of them female.
- [R] Tran & Tran, RAUPEX: Table 4, operators A-D (sex, weight, height, upper arm l1 /
  forearm l2 in mm).

The paper gives the Myoshirt participants only as ranges, so the two presets are the ends of
those ranges (lightest and shortest, heaviest and tallest); which end was the female
participant is not stated, and the light end is taken as female because the segment table
of a female fits a 1.60 m, 53 kg person better. Everything else (impairment 0, right side)
is the PatientProfile default: the papers tested healthy volunteers.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.patient import PatientProfile


@dataclass(frozen=True)
class Preset:
    """A named starting point for a profile.

    Attributes:
        label: shown in the preset dropdown.
        profile: the profile it fills in.
        source: where the numbers come from.
    """

    label: str
    profile: PatientProfile
    source: str


PRESETS: tuple[Preset, ...] = (
    Preset(
        "95th-percentile US male (1.87 m, 128.8 kg)",
        PatientProfile("us-male-p95", "male", 1.87, 128.8),
        "[M] II-A",
    ),
    Preset(
        "Myoshirt participant, light end (1.60 m, 53 kg)",
        PatientProfile("myoshirt-light", "female", 1.60, 53.0),
        "[M] II-F, range ends",
    ),
    Preset(
        "Myoshirt participant, heavy end (1.90 m, 80 kg)",
        PatientProfile("myoshirt-heavy", "male", 1.90, 80.0),
        "[M] II-F, range ends",
    ),
    Preset(
        "RAUPEX operator A (man, 1.70 m, 72 kg)",
        PatientProfile("raupex-A", "male", 1.70, 72.0, upper_arm_m=0.292, forearm_m=0.240),
        "[R] Table 4",
    ),
    Preset(
        "RAUPEX operator B (woman, 1.61 m, 62 kg)",
        PatientProfile("raupex-B", "female", 1.61, 62.0, upper_arm_m=0.272, forearm_m=0.220),
        "[R] Table 4",
    ),
    Preset(
        "RAUPEX operator C (man, 1.66 m, 68.5 kg)",
        PatientProfile("raupex-C", "male", 1.66, 68.5, upper_arm_m=0.285, forearm_m=0.231),
        "[R] Table 4",
    ),
    Preset(
        "RAUPEX operator D (man, 1.72 m, 74 kg)",
        PatientProfile("raupex-D", "male", 1.72, 74.0, upper_arm_m=0.308, forearm_m=0.255),
        "[R] Table 4",
    ),
)


def preset(label: str) -> Preset:
    """The preset called ``label``; KeyError lists the valid labels."""
    for p in PRESETS:
        if p.label == label:
            return p
    raise KeyError(f"preset must be one of {[p.label for p in PRESETS]}, got {label!r}")
