"""What a therapist set on a device (mode, parameters, exercise), kept across a device switch.

The engine builds a fresh device on every switch. These functions take the settings off the
device being left and put them back when it is selected again, so that switching away and
back does not return it to its defaults without a word.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from sim.devices.base import Device, DeviceError
from sim.params import ParamError


@dataclass(frozen=True)
class DeviceSettings:
    """A device's settings as a therapist left them.

    Attributes:
        mode: the operating mode.
        params: the requested parameter values (targets, not the ramping values), SI units as
            the parameters' names say.
        exercise: the selected exercise as the device's status gives it, or None.
    """

    mode: str
    params: Mapping[str, float]
    exercise: Mapping[str, Any] | None


def settings_of(device: Device) -> DeviceSettings:
    """The settings ``device`` runs with now."""
    exercise = device.status_extra().get("exercise")
    return DeviceSettings(
        mode=device.mode,
        params=MappingProxyType(device.params.targets()),
        exercise=MappingProxyType(dict(exercise)) if isinstance(exercise, Mapping) else None,
    )


def restore_settings(device: Device, settings: DeviceSettings) -> dict[str, Any]:
    """Apply ``settings`` to a freshly built, idle ``device``; what differed from its defaults.

    Returns ``{"mode": ..., "params": {...}, "exercise": {...}}`` with only the entries that
    changed the device (empty if it was left at its defaults). A setting the new device
    refuses (it cannot, being the same device, but a device's checks may tighten) is left at
    its default rather than stopping the switch.
    """
    fresh = settings_of(device)
    restored: dict[str, Any] = {}
    if settings.mode != fresh.mode and settings.mode in device.modes:
        device.set_mode(settings.mode)
        restored["mode"] = settings.mode
    changed = {k: v for k, v in settings.params.items() if fresh.params.get(k) != v}
    if changed:
        try:
            device.params.request(device.params.validate(changed), immediately=True)
            restored["params"] = changed
        except ParamError:
            pass
    if settings.exercise is not None and settings.exercise != fresh.exercise:
        exercise = dict(settings.exercise)
        try:
            device.validate_exercise(exercise)
            device.select_exercise(exercise)
            restored["exercise"] = exercise
        except DeviceError:
            pass
    return restored
