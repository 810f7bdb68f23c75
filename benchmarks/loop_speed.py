"""Loop speed: bare mj_step vs the full engine tick, and a protocol's real-time factor.

Prints, per device: bare ``mj_step`` steps/s on the device's own model, the full engine's ticks/s
(sensors, wearer, controller, supervisor, physics, snapshot), their ratio in simulated time, the
real-time factor of a headless run, and the peak resident memory of this process.

    python benchmarks/loop_speed.py [--device myoshirt|raupex|cable4|all] [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import mujoco

from sim.devices import available_devices, make_device
from sim.engine import Engine


def bare_step_rate(model_xml: str, seconds: float) -> float:
    """mj_step calls per wall second on a fresh copy of the model, no control."""
    model = mujoco.MjModel.from_xml_string(model_xml)
    data = mujoco.MjData(model)
    steps = int(seconds / model.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - start)


def engine_tick_rate(
    device_name: str, seconds: float, **kwargs: object
) -> tuple[float, float, float]:
    """(ticks per wall second, ticks per CPU second, mj_step substeps per tick) of the full loop."""
    device = make_device(device_name, **kwargs)
    engine = Engine(device, seed=1)
    engine.submit({"op": "start"})
    ticks = int(seconds / engine.dt_s)
    start, cpu = time.perf_counter(), time.process_time()
    engine.run(seconds)
    rate = ticks / (time.perf_counter() - start)
    cpu_rate = ticks / (time.process_time() - cpu)
    substeps = engine.dt_s / mujoco.MjModel.from_xml_string(device.model_xml).opt.timestep
    return rate, cpu_rate, substeps


PROTOCOLS = (
    ("myoshirt", "protocols/myoshirt_testbench.toml"),
    ("raupex", "protocols/raupex_active.toml"),
)
"""Per device, the protocol whose headless run's real-time factor is printed."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="all")
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="simulated seconds per measurement"
    )
    args = parser.parse_args()
    names = available_devices() if args.device == "all" else (args.device,)
    for name in names:
        device = make_device(name)
        bare = bare_step_rate(device.model_xml, args.seconds)
        ticks, cpu_ticks, substeps = engine_tick_rate(name, args.seconds)
        sim_per_wall_bare = bare * mujoco.MjModel.from_xml_string(device.model_xml).opt.timestep
        sim_per_wall_engine = ticks * device.control_dt_s
        print(f"[{name}]")
        print(f"  bare mj_step:        {bare:10.0f} steps/s  = {sim_per_wall_bare:6.1f}x real time")
        print(
            f"  full engine tick:    {ticks:10.0f} ticks/s  = {sim_per_wall_engine:6.1f}x real time ({substeps:.0f} substeps/tick)"
        )
        print(
            f"  full engine, CPU time: {cpu_ticks * device.control_dt_s:6.1f}x real time"
            " (one core's work, unaffected by other load)"
        )
        print(
            f"  engine / bare (sim time per wall second): {sim_per_wall_engine / sim_per_wall_bare:.3f}"
        )
    for name, protocol in PROTOCOLS:
        if name in names:
            _protocol_speed(protocol)
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {peak_mib:.0f} MiB")


def _protocol_speed(protocol: str) -> None:
    """Run ``protocol`` in one process and print its simulated seconds per wall second.

    Simulated time is read from the recording (the last state's time of each condition), so it
    counts every tick the runner simulated, lead-in and run-out included.
    """
    import tempfile
    from pathlib import Path

    from protocols.recording import read_messages
    from protocols.runner import run_protocol

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_protocol(protocol, out, jobs=1)
        wall = time.perf_counter() - start
        last_t: dict[str, float] = {}
        for topic, message in read_messages(Path(out) / "recording.mcap"):
            if topic.endswith("/state"):
                last_t[topic] = float(message["t"])
    sim_s = sum(last_t.values())
    print(
        f"[{protocol}] {len(last_t)} conditions, {sim_s:.0f} s simulated in "
        f"{wall:.1f} s wall (one process) = {sim_s / wall:.1f}x real time"
    )


if __name__ == "__main__":
    main()
