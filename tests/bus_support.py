"""Helpers shared by the bus tests: free ports, waiting, the shipped secure station config."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from console.bus.station import BusStation
from sim.engine import Engine
from tests.support import free_port

__all__ = ["EXAMPLES", "free_port", "secure_config", "wait_for"]

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "zenoh"


def wait_for(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Poll ``condition`` until it holds or ``timeout_s`` passes; its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return bool(condition())


def secure_config(tmp_path: Path, port: int) -> Path:
    """The shipped station example on ``port`` (credentials copied beside it)."""
    text = (
        (EXAMPLES / "station.json5")
        .read_text()
        .replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}")
    )
    path = tmp_path / "station.json5"
    path.write_text(text)
    shutil.copy(EXAMPLES / "credentials.txt", tmp_path / "credentials.txt")
    return path


@contextmanager
def running_secure_station(
    engine: Engine, name: str, tmp_path: Path
) -> Iterator[tuple[BusStation, str]]:
    """Station ``name`` with the shipped secure configuration (commands on) on a free port;
    yields the station and the endpoint clients connect to."""
    port = free_port()
    bus = BusStation(
        engine, name, zenoh_config=str(secure_config(tmp_path, port)), commands_enabled=True
    )
    bus.start()
    try:
        yield bus, f"tcp/127.0.0.1:{port}"
    finally:
        bus.close()
