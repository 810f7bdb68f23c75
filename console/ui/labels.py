"""What the console calls devices, modes, joints, exercises, parameters and metrics.

Commands, bus payloads, protocol files and the database keep the keys the code declares
(``myoshirt``, ``IF``, ``q2``, ``k_shoulder_nm_rad``); a therapist reads words. Parameters are
declared with their unit as a suffix of the name (``k_shoulder_nm_rad``,
``tracking_error_limit_deg``), and the console shows them as words with the unit in brackets
(``K shoulder [N m/rad]``, ``Tracking error limit [deg]``), derived here rather than declared a
second time, so a new device's parameters read the same way. What a parameter does is said in
plain words (``PARAM_HINTS``); the declared descriptions cite the papers' equations and tables,
which is for developers, and a parameter without a plain hint gets its description with the
citations taken out (``plain_text``).

The controllers keep the short names the papers use (DF, DFF and IF in the Myoshirt paper, the
cable exoskeleton's PD feedback with inverse-dynamics feed-forward), with their meaning in
words beside them (``MODES``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from sim.control.cable4_kinematics import JOINT_LABELS

DEVICE_LABELS: dict[str, str] = {
    "myoshirt": "Myoshirt: shoulder exosuit",
    "raupex": "RAUPEX: shoulder-elbow exoskeleton",
    "cable4": "Cable-driven arm exoskeleton (4 joints)",
}
"""What the console calls each device (its key stays in commands, payloads and files)."""


def device_label(name: str) -> str:
    """The device as the console shows it, e.g. ``"raupex"`` ->
    ``"RAUPEX: shoulder-elbow exoskeleton"``; a device without a label keeps its key."""
    return DEVICE_LABELS.get(name, name)


def device_of_label(label: str, names: Sequence[str]) -> str | None:
    """The key among ``names`` that ``label`` shows (a key itself counts too), else None."""
    for name in names:
        if label in (name, device_label(name)):
            return name
    return None


MODES: dict[str, dict[str, tuple[str, str]]] = {
    "myoshirt": {
        "unpowered": ("unpowered", "no support"),
        "DF": ("DF", "direct force control"),
        "DFF": ("DFF", "DF with friction compensation"),
        "IF": ("IF", "indirect force control"),
    },
    "raupex": {
        "automatic": ("automatic", "by the patient's force"),
        "active": ("active", "the robot leads"),
        "passive": ("passive", "the patient leads"),
    },
    "cable4": {
        "pd_ff": ("PD + feed-forward", ""),  # its name says it; MODE_NOTES says more
    },
}
"""Per device, each mode's short name (the papers') and its meaning in words: the Myoshirt
paper's controllers (II-D: DF, "closed-loop direct force controller", DFF, the same "with
friction compensation", IF, "closed-loop indirect force controller", which regulates the
motor's velocity), RAUPEX's modes (sec. 3.3) and the cable exoskeleton's "PD feedback
controller combined with inverse dynamic feedforward" (sec. III, eq. 9)."""

MODE_NOTES: dict[str, dict[str, str]] = {
    "myoshirt": {
        "unpowered": "The suit gives no support: the motor does not pull the tendon.",
        "DF": "Direct force control: the motor pulls the tendon straight to the support force "
        "the arm's elevation calls for.",
        "DFF": "Direct force control with friction compensation: as DF, with the cable's "
        "friction made up for from the motor's speed. Tested on the bench only: it tracked the "
        "force worse than DF.",
        "IF": "Indirect force control: the support force is reached through the motor's speed, "
        "which also follows the arm's movement; the best force tracking of the three.",
    },
    "raupex": {
        "automatic": "The robot leads (active) until the patient pushes on the cuffs harder "
        "than the Mode threshold; then it follows the patient (passive).",
        "active": "The robot moves the arm through the exercise; the patient may go along.",
        "passive": "The robot follows the patient's own movement; the exercise only guides.",
    },
    "cable4": {
        "pd_ff": "PD feedback on every cable's length plus inverse-dynamics feed-forward: each "
        "cable follows the length the planned movement needs, on top of the tensions that "
        "carry the arm along it.",
    },
}
"""A sentence on what each mode does, shown under the mode choice."""


def mode_name(device: str, mode: str) -> str:
    """The mode's short name, as the papers write it (``pd_ff`` -> ``PD + feed-forward``)."""
    return MODES.get(device, {}).get(mode, (mode, ""))[0]


def mode_label(device: str, mode: str) -> str:
    """The mode with its meaning, short enough for the mode choice, e.g. ``("myoshirt",
    "DF")`` -> ``"DF (direct force control)"``; a mode without one keeps its key. The sentence
    under the choice says more (``mode_note``)."""
    short, meaning = MODES.get(device, {}).get(mode, (mode, ""))
    return f"{short} ({meaning})" if meaning else short


def mode_of_label(device: str, label: str, modes: Sequence[str]) -> str | None:
    """The key among ``modes`` that ``label`` shows (a key itself counts too), else None."""
    for mode in modes:
        if label in (mode, mode_label(device, mode)):
            return mode
    return None


def mode_note(device: str, mode: str) -> str:
    """What ``mode`` does, in a sentence (empty if the console has none)."""
    return MODE_NOTES.get(device, {}).get(mode, "")


def joint_words(label: str) -> str:
    """A joint motion's declared label in words: ``shoulder_lateral_medial_rotation`` ->
    ``shoulder lateral/medial rotation``, ``elbow_flexion_extension`` -> ``elbow
    flexion/extension``."""
    joint, *motions = label.split("_")
    if motions and motions[-1] == "rotation":
        return f"{joint} {'/'.join(motions[:-1])} rotation"
    return f"{joint} {'/'.join(motions)}" if motions else joint


CABLE4_JOINTS: dict[str, str] = {
    f"q{k + 1}": joint_words(label) for k, label in enumerate(JOINT_LABELS)
}
"""The cable exoskeleton's joints q1..q4 (its papers' names) in words: shoulder
flexion/extension, shoulder adduction/abduction, shoulder lateral/medial rotation, elbow
flexion/extension (sim/control/cable4_kinematics.py)."""


def joint_label(q: str) -> str:
    """A cable-exoskeleton joint with its name, e.g. ``"q2"`` -> ``"Shoulder
    adduction/abduction (q2)"``; anything else as it is."""
    words = CABLE4_JOINTS.get(q)
    return f"{words[0].upper()}{words[1:]} ({q})" if words else q


def joint_phrase(q: str) -> str:
    """A cable-exoskeleton joint named within a sentence: ``"q2"`` -> ``"shoulder
    adduction/abduction (q2)"``; anything else as it is."""
    words = CABLE4_JOINTS.get(q)
    return f"{words} ({q})" if words else q


SPEED_NAMES: dict[int, str] = {1: "slow", 2: "medium", 3: "fast"}
"""RAUPEX's speed levels j of Ex_ij (assets/raupex/exercises.toml)."""
PAPER_SPEEDS_DEG_S: dict[int, float] = {1: 45.0, 2: 112.5, 3: 270.0}
"""The paper's speed of each level (pi/4, 5pi/8, 3pi/2 rad/s) [deg/s], the shipped library's."""


def speed_text(level: int, speeds_deg_s: Mapping[int, float] | None = None) -> str:
    """A speed level in words, e.g. ``2`` -> ``"medium, 112.5 deg/s"``."""
    name = SPEED_NAMES.get(level, f"speed {level}")
    speed = (speeds_deg_s or PAPER_SPEEDS_DEG_S).get(level)
    return f"{name}, {speed:g} deg/s" if speed is not None else name


def exercise_text(
    exercise: Mapping[str, Any], speeds_deg_s: Mapping[int, float] | None = None
) -> str:
    """An exercise (as the device's status gives it) in words with its main values, e.g.
    ``sine 0.5 Hz, amplitude 35 deg, offset 50 deg``, ``Ex_53 (complexity 5, fast, 270
    deg/s)``, ``the patient's own movement, 6 movements``, ``elbow flexion/extension (q4), 5
    repetitions``.

    Args:
        exercise: the exercise object.
        speeds_deg_s: RAUPEX's speed of each level, where its library is at hand.
    """
    kind = exercise.get("kind")
    repetitions = exercise.get("repetitions")
    if kind in ("sine", "sweep") or "frequency_hz" in exercise:
        parts = [f"{_number(exercise.get('frequency_hz'))} Hz"]
        parts += [
            f"{word} {_number(exercise[key])} deg"
            for key, word in (("amplitude_deg", "amplitude"), ("offset_deg", "offset"))
            if key in exercise
        ]
        return f"{kind or 'sine'} {', '.join(parts)}"
    if kind == "random":
        count = f", {repetitions} movements" if repetitions is not None else ""
        return f"the patient's own movement{count}"
    if "complexity" in exercise and "speed" in exercise:
        name = exercise.get("name") or f"Ex_{exercise['complexity']}{exercise['speed']}"
        level = int(exercise["speed"])
        return f"{name} (complexity {exercise['complexity']}, {speed_text(level, speeds_deg_s)})"
    if "sequence" in exercise:
        return "exercises " + ", ".join(map(str, exercise["sequence"]))
    if "name" in exercise:
        return str(exercise["name"])
    times = f", {repetitions} repetitions" if repetitions is not None else ""
    if "segment" in exercise:
        return f"{joint_phrase(str(exercise['segment']))}{times}"
    if "segments" in exercise:
        joints = ", ".join(joint_phrase(str(q)) for q in exercise["segments"])
        return f"one after the other: {joints}{times}"
    if "waypoints_deg" in exercise:
        return f"a path through {len(exercise['waypoints_deg'])} postures{times}"
    return str(kind or "(none)")


def _number(value: object) -> str:
    """A value as the console writes it in a sentence (``0.5``, ``35``); ``?`` if missing."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "?"
    return f"{float(value):g}"


GAIN_TOKENS = {"kp": "Kp", "ki": "Ki", "kd": "Kd", "ks": "Ks"}
"""Controller gains, written as in control texts."""
SHORT_TOKEN_CHARS = 3
"""A leading token this short is a symbol or a controller's name (J, K, DF, DFF, IF), so it is
written in capitals; a longer one is a word."""


def _unit_letters(unit: str) -> str:
    """The unit as the name's suffix spells it: lower case, letters and digits only."""
    return "pct" if unit == "%" else re.sub(r"[^a-z0-9]", "", unit.lower())


DIMENSIONLESS_UNITS = frozenset({"", "1", "-"})
"""How declared parameters spell "no unit"; the console shows none rather than "[1]"."""


def shown_unit(unit: str) -> str:
    """``unit`` as the console shows it: empty for a dimensionless parameter."""
    return "" if unit.strip() in DIMENSIONLESS_UNITS else unit


def with_unit(text: str, unit: str) -> str:
    """``text`` followed by ``unit`` if it has one, e.g. ``"0.5"`` for a gain, ``"30 N m/rad"``."""
    shown = shown_unit(unit)
    return f"{text} {shown}" if shown else text


PARAM_HINTS: dict[str, str] = {
    # Myoshirt
    "support_pct": "How much of the arm's weight the suit carries: the share of the torque "
    "the arm's weight puts on the shoulder that the suit supplies",
    "df_kp": "DF (direct force control): proportional gain, how strongly a force error "
    "drives the motor",
    "df_ki": "DF (direct force control): integral gain, how quickly a lasting force error is "
    "taken out",
    "dff_kp": "DFF (direct force control with friction compensation): proportional gain, how "
    "strongly a force error drives the motor",
    "dff_ki": "DFF (direct force control with friction compensation): integral gain, how "
    "quickly a lasting force error is taken out",
    "if_kp": "IF (indirect force control): proportional gain, how strongly a force error "
    "changes the motor's speed",
    "if_ki": "IF (indirect force control): integral gain, how quickly a lasting force error is "
    "taken out",
    "if_ks": "IF (indirect force control): how much the motor follows the arm's own movement "
    "speed, so that the support keeps up as the arm moves",
    "tendon_force_limit_n": "Safety: the drives switch off when the tendon pulls harder than this",
    # RAUPEX
    "j_shoulder_kgm2": "Inertia the robot gives the shoulder: higher feels heavier to set going "
    "and to stop",
    "j_elbow_kgm2": "Inertia the robot gives the elbow: higher feels heavier to set going and "
    "to stop",
    "d_shoulder_nm_s_rad": "Damping at the shoulder: higher brakes fast movements more and "
    "steadies the arm; too low lets it swing",
    "d_elbow_nm_s_rad": "Damping at the elbow: higher brakes fast movements more and steadies "
    "the arm; too low lets it swing",
    "k_shoulder_nm_rad": "Stiffness at the shoulder: how firmly the robot pulls the arm towards "
    "the exercise's next position",
    "k_elbow_nm_rad": "Stiffness at the elbow: how firmly the robot pulls the forearm towards "
    "the exercise's next position",
    "force_kp": "Weight support: 0 = the robot carries the arm's whole weight, 1 = the patient "
    "carries their own arm",
    "force_kd_s": "Damping of the force loop: keep it small, larger values make the robot jittery",
    "mode_threshold_n": "Automatic mode: the patient's push on the cuffs above which the robot "
    "follows the patient (passive); below a third of it the robot leads again (active)",
    "tracking_error_limit_deg": "Safety: the robot stops and holds the arm when it and the arm, "
    "or the arm and the exercise, are further apart than this",
    "interaction_force_limit_n": "Safety: the drives switch off when the force at either cuff "
    "is higher than this",
    "joint_speed_limit_deg_s": "Safety: the robot stops and holds the arm when the shoulder or "
    "the elbow moves faster than this",
    # cable exoskeleton
    "kp_n_m": "How strongly every cable corrects a difference from the length the movement "
    "needs (PD feedback, proportional part)",
    "kd_ns_m": "How strongly every cable damps a difference in its speed (PD feedback, "
    "derivative part)",
    "tension_trip_n": "Safety: the drives switch off when a cable pulls harder than this",
    "workspace_tolerance_deg": "Safety: the drives switch off when the arm goes this far beyond "
    "the exoskeleton's range of motion",
}
"""What each shipped parameter does, in plain words (the declared descriptions cite the papers'
equations and symbols, for developers)."""

_PLAIN = (
    # A citation in brackets: "(eq. 8-9)", "(sec. 4.1, no range given)", "(paper Table II)".
    (re.compile(r"\s*\([^()]*\b(?:eq|eqs|sec|fig|table)\b\.?[^()]*\)", re.IGNORECASE), ""),
    (re.compile(r"\s+of eq\.\s*\d+(?:-\d+)?"), ""),
    (re.compile(r"\bthe Table II range\b"), "the range of motion"),
    (re.compile(r"\b(?:paper )?Table II\b"), "the range of motion"),
    (re.compile(r"\s*\btau_g\b"), ""),  # "gravity torque tau_g": the words say it
)


def plain_text(text: str) -> str:
    """``text`` without the papers' citations (equations, sections, tables), the cable
    exoskeleton's joints in words, e.g. ``"K_p of eq. 9, every cable"`` -> ``"K_p, every
    cable"``, ``"outside Table II (q1 shoulder_flexion_extension = 55.0 deg"`` -> ``"outside the
    range of motion (q1 shoulder flexion/extension = 55.0 deg"``."""
    for pattern, replacement in _PLAIN:
        text = pattern.sub(replacement, text)
    for label in JOINT_LABELS:
        text = text.replace(label, joint_words(label))
    return text


def param_hint(description: str, unit: str, name: str = "") -> str:
    """What a parameter does (``PARAM_HINTS`` for ``name``, else its description in plain
    words), with its unit in brackets if it has one."""
    text = PARAM_HINTS.get(name) or plain_text(description)
    shown = shown_unit(unit)
    return f"{text} [{shown}]" if shown else text


def param_label(name: str, unit: str) -> str:
    """``name`` [unit] as the console shows it, e.g. ``("d_elbow_nm_s_rad", "N m s/rad")`` ->
    ``"D elbow [N m s/rad]"``.

    The name's trailing tokens that spell part of the unit are its unit suffix and are left
    out; the unit follows in brackets (none for a dimensionless one: ``Force Kp``).
    """
    tokens = name.split("_")
    letters = _unit_letters(unit)
    while len(tokens) > 1 and letters and tokens[-1] in letters:
        tokens.pop()
    words = [GAIN_TOKENS.get(t, t) for t in tokens]
    first = tokens[0]
    if first not in GAIN_TOKENS:
        words[0] = first.upper() if len(first) <= SHORT_TOKEN_CHARS else first.capitalize()
    shown = shown_unit(unit)
    return f"{' '.join(words)} [{shown}]" if shown else " ".join(words)


METRIC_UNITS = (
    ("_n2_rad2", "N²/rad²"),
    ("_deg", "deg"),
    ("_nm", "N m"),
    ("_rad", "rad"),
    ("_n", "N"),
    ("_m", "m"),
)
"""A metric name's unit suffix and the unit it stands for, the longer suffix first."""
METRIC_TOKENS = {"rmse": "RMSE", "sparc": "SPARC", "ae": "AE", "if": "IF", "theta": "θ"}
"""Measures and symbols, written as the papers write them."""
METRIC_WORDS = {"pos": "position"}


def metric_label(name: str) -> str:
    """A session metric as the console shows it, e.g. ``force_rmse_n`` -> ``Force RMSE [N]``,
    ``if_shoulder_n2_rad2`` -> ``IF shoulder [N²/rad²]``, ``q1_rmse_deg`` -> ``Shoulder
    flexion/extension (q1) RMSE [deg]``.

    The unit suffix (``METRIC_UNITS``) goes into brackets; a name without one (an index, a
    count) gets none. A leading word is capitalised; a measure or a symbol (``θ``) is not, and
    a cable-exoskeleton joint (``q1``) is named with its motion.
    """
    unit = ""
    for suffix, spelled in METRIC_UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            name, unit = name[: -len(suffix)], spelled
            break
    tokens = name.split("_")
    words = [METRIC_TOKENS.get(t, METRIC_WORDS.get(t, t)) for t in tokens]
    if tokens[0] in CABLE4_JOINTS:
        words[0] = joint_label(tokens[0])
    elif tokens[0] not in METRIC_TOKENS and words[0].isalpha():
        words[0] = words[0].capitalize()
    label = " ".join(words)
    return f"{label} [{unit}]" if unit else label


def restored_settings_text(
    restored: Mapping[str, object],
    units: Mapping[str, str],
    labels: Mapping[str, str] | None = None,
    device: str = "",
    speeds_deg_s: Mapping[int, float] | None = None,
) -> str:
    """What a device selected again took back, in words, e.g. ``mode DF (direct force
    control); exercise sine 0.5 Hz, amplitude 35 deg, offset 50 deg; Support [% of arm weight]
    10``.

    Args:
        restored: the ``restored`` of a ``device_changed`` event (mode, params, exercise).
        units: each parameter's unit, for its label.
        labels: a parameter's own label where its slider has one (else ``param_label``).
        device: the device's key, for its modes' meaning.
        speeds_deg_s: RAUPEX's speed of each level (see ``exercise_text``).
    """
    labels = labels or {}
    parts: list[str] = []
    if "mode" in restored:
        parts.append(f"mode {mode_label(device, str(restored['mode']))}")
    exercise = restored.get("exercise")
    if isinstance(exercise, Mapping):
        parts.append(f"exercise {exercise_text(exercise, speeds_deg_s)}")
    params = restored.get("params")
    if isinstance(params, Mapping):
        parts += [
            f"{labels.get(name) or param_label(name, units.get(name, ''))} {float(value):g}"
            for name, value in params.items()
        ]
    return "; ".join(parts)


def screen_name(client_id: int) -> str:
    """How the console names one connected browser to the people at the screens: ``screen 1``
    for viser's client 0. Each page shows its own in the role line, so a stop pressed on
    ``screen 2`` can be traced to the page that says so."""
    return f"screen {client_id + 1}"
