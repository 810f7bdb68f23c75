"""What the console calls a device's parameters and a session's metrics: labels derived from
the declared names.

Parameters are declared for commands and snapshots, with their unit as a suffix of the name
(``k_shoulder_nm_rad``, ``tracking_error_limit_deg``). The console shows them to a therapist as
words with the unit in brackets (``K shoulder [N m/rad]``, ``Tracking error limit [deg]``),
derived here rather than declared a second time, so a new device's parameters read the same
way. The declared name stays in the hints, where it is what a bus command or script uses.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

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


def param_hint(description: str, unit: str) -> str:
    """A parameter's description with its unit in brackets, if it has one."""
    shown = shown_unit(unit)
    return f"{description} [{shown}]" if shown else description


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
    ``if_shoulder_n2_rad2`` -> ``IF shoulder [N²/rad²]``, ``q1_rmse_deg`` -> ``q1 RMSE [deg]``.

    The unit suffix (``METRIC_UNITS``) goes into brackets; a name without one (an index, a
    count) gets none. A leading word is capitalised; a measure, a symbol (``θ``) or a joint's
    name (``q1``) is not.
    """
    unit = ""
    for suffix, spelled in METRIC_UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            name, unit = name[: -len(suffix)], spelled
            break
    tokens = name.split("_")
    words = [METRIC_TOKENS.get(t, METRIC_WORDS.get(t, t)) for t in tokens]
    if tokens[0] not in METRIC_TOKENS and words[0].isalpha():
        words[0] = words[0].capitalize()
    label = " ".join(words)
    return f"{label} [{unit}]" if unit else label


def restored_settings_text(
    restored: Mapping[str, object],
    units: Mapping[str, str],
    labels: Mapping[str, str] | None = None,
) -> str:
    """What a device selected again took back, in words, e.g. ``mode DF; Support [%] 10``.

    Args:
        restored: the ``restored`` of a ``device_changed`` event (mode, params, exercise).
        units: each parameter's unit, for its label.
        labels: a parameter's own label where its slider has one (else ``param_label``).
    """
    labels = labels or {}
    parts: list[str] = []
    if "mode" in restored:
        parts.append(f"mode {restored['mode']}")
    exercise = restored.get("exercise")
    if isinstance(exercise, Mapping):
        name = exercise.get("name") or exercise.get("segment") or exercise.get("kind")
        parts.append(f"exercise {name}")
    params = restored.get("params")
    if isinstance(params, Mapping):
        parts += [
            f"{labels.get(name) or param_label(name, units.get(name, ''))} {float(value):g}"
            for name, value in params.items()
        ]
    return "; ".join(parts)
