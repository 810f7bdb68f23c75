"""Per-device protocol hooks: how a condition builds its device, what it logs, how it is scored.

Each device's module provides one object with this interface; the runner stays generic.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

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
