"""Checks of what a person types, before anything reaches the engine.

Every refusal is an ``InputError`` whose message names the field and the accepted range, so
the console can show it as a notification and keep the previous value.
"""

from __future__ import annotations

import math


class InputError(ValueError):
    """A typed value that is not accepted; the message says why."""


def parse_number(text: object, name: str, minimum: float, maximum: float, unit: str = "") -> float:
    """``text`` as a finite float within ``minimum..maximum`` [unit].

    Accepts a number or its decimal text (a comma as decimal separator too, as typed on
    many European keyboards); refuses anything else, naming ``name``.
    """
    suffix = f" {unit}" if unit else ""
    if isinstance(text, bool):
        raise InputError(
            f"{name} must be a number within {minimum:g}..{maximum:g}{suffix}, got {text!r}"
        )
    if isinstance(text, (int, float)):
        value = float(text)
    elif isinstance(text, str):
        cleaned = text.strip().replace(",", ".")
        if len(cleaned) > 32:
            raise InputError(f"{name}: {len(cleaned)} characters is too long for a number")
        try:
            value = float(cleaned)
        except ValueError:
            raise InputError(
                f"{name} must be a number within {minimum:g}..{maximum:g}{suffix}, got {text!r}"
            ) from None
    else:
        raise InputError(f"{name} must be a number, got {type(text).__name__}")
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {text!r}")
    if not (minimum <= value <= maximum):
        raise InputError(f"{name} must be within {minimum:g}..{maximum:g}{suffix}, got {value:g}")
    return value


def format_number(value: float, digits: int = 3) -> str:
    """Short text of a number for an input field (no trailing zeros)."""
    text = f"{value:.{digits}f}".rstrip("0").rstrip(".")
    return text if text not in ("", "-0") else "0"
