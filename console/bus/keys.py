"""Key expressions of the state bus: ``rehab/<station>/{state,event,status,cmd,alive}``."""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "rehab"
STATION_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
"""A station name is one key-expression chunk: no ``/``, no wildcards (``*``, ``$``), no ``?#``."""

ALL_STATE = f"{PREFIX}/*/state"
ALL_EVENT = f"{PREFIX}/*/event"
ALL_STATUS = f"{PREFIX}/*/status"
ALL_CMD = f"{PREFIX}/*/cmd"
ALL_ALIVE = f"{PREFIX}/*/alive"


class BusConfigError(ValueError):
    """A bus setting that cannot work; the message names the setting and what is valid."""


def check_station(station: object) -> str:
    """``station`` if it is a valid station name, else BusConfigError saying what is valid."""
    if not isinstance(station, str) or not STATION_PATTERN.match(station):
        raise BusConfigError(
            "station must be 1..64 characters of letters, digits, '_', '.', '-' "
            f"(starting with a letter or digit), got {station!r}"
        )
    return station


def station_of(key: str) -> str:
    """The station chunk of a bus key (``rehab/<station>/...``); '' if it is not a bus key."""
    parts = str(key).split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == PREFIX else ""


@dataclass(frozen=True)
class StationKeys:
    """The concrete key expressions of one station."""

    station: str

    def __post_init__(self) -> None:
        check_station(self.station)

    @property
    def state(self) -> str:
        return f"{PREFIX}/{self.station}/state"

    @property
    def event(self) -> str:
        return f"{PREFIX}/{self.station}/event"

    @property
    def status(self) -> str:
        return f"{PREFIX}/{self.station}/status"

    @property
    def cmd(self) -> str:
        return f"{PREFIX}/{self.station}/cmd"

    @property
    def alive(self) -> str:
        return f"{PREFIX}/{self.station}/alive"
