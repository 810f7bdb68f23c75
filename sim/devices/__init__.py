"""Device registry: build a device by name (imports lazily so one device's model is not paid by another)."""

from __future__ import annotations

from typing import Any

from sim.devices.base import Device, DeviceError

DEVICE_NAMES = ("myoshirt", "raupex", "cable4")


def make_device(name: str, **kwargs: Any) -> Device:
    """A new device called ``name`` (one of DEVICE_NAMES); DeviceError lists the valid ones."""
    if name == "myoshirt":
        from sim.devices.myoshirt import Myoshirt

        return Myoshirt(**kwargs)
    if name == "raupex":
        from sim.devices.raupex import Raupex

        return Raupex(**kwargs)
    if name == "cable4":
        from sim.devices.cable4 import Cable4

        return Cable4(**kwargs)
    raise DeviceError(f"device must be one of {list(DEVICE_NAMES)}, got {name!r}")


def available_devices() -> tuple[str, ...]:
    """Devices whose implementation is present in this build."""
    import importlib.util

    found = []
    for name in DEVICE_NAMES:
        if importlib.util.find_spec(f"sim.devices.{name}") is not None:
            found.append(name)
    return tuple(found)


__all__ = ["DEVICE_NAMES", "Device", "DeviceError", "available_devices", "make_device"]
