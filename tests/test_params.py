"""The parameter table: values in force as the engine and other threads read them."""

from __future__ import annotations

import sys
import threading

from sim.params import ParamSpec, ParamTable


def test_a_reader_on_another_thread_never_leaves_a_stale_value_in_force() -> None:
    # The console and the bus read the values in force (status, panels) while the engine
    # thread ramps them. A reader must not leave behind a view older than the engine's last
    # step: the controller and the snapshot would use and report it (and once the ramp has
    # arrived, for good). Frequent thread switches make the interleaving likely.
    table = ParamTable([ParamSpec("gain", 50.0, 0.0, 100.0, "-", "a gain", ramp_time_s=1.0)])
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            table.in_force()

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    stale = []
    try:
        for tick in range(60_000):
            if tick % 1_500 == 0:
                table.request({"gain": 0.0 if table["gain"] > 50.0 else 100.0})
            table.advance(0.001)
            if table.in_force()["gain"] != table["gain"]:
                stale.append((tick, table.in_force()["gain"], table["gain"]))
    finally:
        stop.set()
        reader.join()
        sys.setswitchinterval(interval)
    assert not stale, stale[:5]


def test_the_value_in_force_ramps_at_the_declared_rate_and_arrives() -> None:
    table = ParamTable([ParamSpec("gain", 1.0, 0.0, 2.0, "-", "a gain", ramp_time_s=1.0)])
    view = table.in_force()
    table.request({"gain": 0.5})
    assert table.in_force()["gain"] == 1.0, "a request alone changes the target only"
    table.advance(0.1)  # 2.0 per second over the range
    assert table.in_force()["gain"] == 1.0 - 0.2
    assert view["gain"] == 1.0, "a view taken earlier keeps its values"
    for _ in range(10):
        table.advance(0.1)
    assert table.in_force()["gain"] == 0.5 == table.targets()["gain"]
    table.request({"gain": 2.0}, immediately=True)
    assert table.in_force()["gain"] == 2.0
