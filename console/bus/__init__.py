"""The Zenoh state bus of the console: station (publish/status/commands), clients, recorder, CLI.

See docs/bus.md for key expressions, payloads and the security model.
"""

from console.bus.config import BusSecurityError
from console.bus.keys import BusConfigError, StationKeys
from console.bus.station import BusStartError, BusStation

__all__ = ["BusConfigError", "BusSecurityError", "BusStartError", "BusStation", "StationKeys"]
