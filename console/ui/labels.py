"""What the console calls a device's parameters: a label derived from the declared name.

Parameters are declared for commands and snapshots, with their unit as a suffix of the name
(``k_shoulder_nm_rad``, ``tracking_error_limit_deg``). The console shows them to a therapist as
words with the unit in brackets (``K shoulder [N m/rad]``, ``Tracking error limit [deg]``),
derived here rather than declared a second time, so a new device's parameters read the same
way. The declared name stays in the hints, where it is what a bus command or script uses.
"""

from __future__ import annotations

import re

GAIN_TOKENS = {"kp": "Kp", "ki": "Ki", "kd": "Kd", "ks": "Ks"}
"""Controller gains, written as in control texts."""
SHORT_TOKEN_CHARS = 3
"""A leading token this short is a symbol or a controller's name (J, K, DF, DFF, IF), so it is
written in capitals; a longer one is a word."""


def _unit_letters(unit: str) -> str:
    """The unit as the name's suffix spells it: lower case, letters and digits only."""
    return "pct" if unit == "%" else re.sub(r"[^a-z0-9]", "", unit.lower())


def param_label(name: str, unit: str) -> str:
    """``name`` [unit] as the console shows it, e.g. ``("d_elbow_nm_s_rad", "N m s/rad")`` ->
    ``"D elbow [N m s/rad]"``.

    The name's trailing tokens that spell part of the unit are its unit suffix and are left
    out; the unit follows in brackets.
    """
    tokens = name.split("_")
    letters = _unit_letters(unit)
    while len(tokens) > 1 and letters and tokens[-1] in letters:
        tokens.pop()
    words = [GAIN_TOKENS.get(t, t) for t in tokens]
    first = tokens[0]
    if first not in GAIN_TOKENS:
        words[0] = first.upper() if len(first) <= SHORT_TOKEN_CHARS else first.capitalize()
    return f"{' '.join(words)} [{unit}]"
