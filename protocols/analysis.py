"""Per-device protocol hooks: how a condition builds its device, what it logs, how it is scored.

Each device's module provides one object with this interface; the runner stays generic. An
analysis may also have ``validate(protocol)``, which ``protocols.runner.check_protocol`` calls
before any condition is built: the checks of the file that need the device's knowledge
(:func:`check_variant`, :func:`check_exercise_integers` are shared ones), each raising a
ProtocolError at the field's line.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from protocols.schema import protocol_error
from sim.devices.base import Device

if TYPE_CHECKING:
    from protocols.runner import ConditionResult
    from protocols.schema import Condition
    from protocols.schema import Protocol as ProtocolFile


class Analysis(Protocol):
    def build_device(self, protocol: ProtocolFile, condition: Condition) -> Device: ...

    def setup_commands(
        self, protocol: ProtocolFile, condition: Condition
    ) -> list[dict[str, Any]]: ...

    def logged_signals(self, condition: Condition) -> tuple[str, ...]: ...

    def duration_s(self, device: Device, condition: Condition) -> float: ...

    def metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Device
    ) -> dict[str, Any]: ...

    def partial_metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Device
    ) -> dict[str, Any]: ...

    def aggregate(
        self, protocol: ProtocolFile, results: list[ConditionResult]
    ) -> list[dict[str, Any]]: ...

    def write_report(
        self,
        protocol: ProtocolFile,
        results: list[ConditionResult],
        document: dict[str, Any],
        out: Path,
    ) -> None: ...


_MODULES = {
    "myoshirt": "protocols.myoshirt_analysis",
    "raupex": "protocols.raupex_analysis",
    "cable4": "protocols.cable4_analysis",
}


def analysis_for(device: str) -> Analysis:
    """The analysis object of ``device``'s protocols."""
    module = importlib.import_module(_MODULES[device])
    return module.ANALYSIS


def check_variant(protocol: ProtocolFile, variants: tuple[str, ...]) -> None:
    """Refuse a ``protocol.variant`` the device does not have, at its line.

    Args:
        protocol: the parsed file.
        variants: the device's variants (the Myoshirt's ``Myoshirt.variants``); empty for a
            device built one way only, where any variant is refused: it would be recorded in
            results.json as if it had been played.

    Raises:
        ProtocolError: ``field 'protocol.variant': ...`` listing the valid variants, or saying
            that the device has none.
    """
    variant = protocol.variant
    if variant is None or variant in variants:
        return
    where = ("protocol", "variant")
    if not variants:
        message = (
            f"the {protocol.device} device has no variants (remove protocol.variant), "
            f"got {variant!r}"
        )
    else:
        message = f"variant must be one of {list(variants)}, got {variant!r}"
    raise protocol_error(protocol, where, message)


def check_exercise_integers(protocol: ProtocolFile, ranges: Mapping[str, tuple[int, int]]) -> None:
    """Refuse a count or level in a test's exercise that is not an integer within its range.

    Args:
        protocol: the parsed file.
        ranges: exercise key -> (lowest, highest) value it may take, e.g. ``{"periods": (1,
            100)}``; keys a test's exercise lacks are left to the device's defaults.

    A device's own check may take any number there (the Myoshirt plays ``periods = 2.5`` as 2)
    or compare a float equal to a level (RAUPEX's ``complexity = 2.0`` then names no
    exercise), so a count is checked here as what it is, a whole number, and a bool (an int
    to Python) is refused too.

    Raises:
        ProtocolError: ``field 'tests[i].exercise.KEY': expected an integer within LO..HI``.
    """
    checked: set[int] = set()
    for condition in protocol.conditions:
        if condition.test_index in checked:
            continue  # the conditions of one test share its exercise table
        checked.add(condition.test_index)
        for key, (lo, hi) in ranges.items():
            if key not in condition.exercise:
                continue
            value = condition.exercise[key]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise protocol_error(
                    protocol,
                    ("tests", condition.test_index, "exercise", key),
                    f"expected an integer within {lo}..{hi}, got {value!r}",
                )
