"""Bus latency: engine tick -> subscriber in another process, beside bare Zenoh pub -> sub.

Two phases in one run, each ``--duration`` seconds, each to a fresh subscriber process on
loopback TCP:

1. baseline: a bare Zenoh publisher (same session kind, key shape, QoS and payload size as the
   station's state) paced at ``--rate`` from a plain loop, stamping each payload with the wall
   clock just before ``put``;
2. bus: the engine paced to real time with a ``BusStation`` at ``--rate``; the latency runs
   from the engine's snapshot stamp (``wall_ns``, taken at the end of the tick) to the
   subscriber's callback, so it includes the hand-off to the publisher thread and encoding.

Both clocks are this host's wall clock. Prints p50, p99 and max latency [ms] of each phase,
their ratios and the samples lost (seq gaps at the subscriber, and drops inside the station).

    python benchmarks/bus_latency.py               # 60 s per phase at 1 kHz
    python benchmarks/bus_latency.py --duration 5  # a quick look
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from console.bus import BusStation  # noqa: E402
from console.bus import config as bus_config  # noqa: E402
from console.bus.payloads import encode, state_payload  # noqa: E402
from sim.devices import make_device  # noqa: E402
from sim.engine import Engine  # noqa: E402

WARMUP_S = 1.0
"""Samples of the first second of each phase are left out (connection set-up, first allocations)."""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# -- subscriber process -------------------------------------------------------------------------
def subscribe(endpoint: str, key: str) -> None:
    """Collect (receive - stamp) per sample until a line arrives on stdin; print one JSON line."""
    session = zenoh.open(bus_config.client_config(None, [endpoint]))
    latencies: list[int] = []
    seqs: list[int] = []
    first: list[int] = []

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.time_ns()
        value = json.loads(sample.payload.to_bytes())
        if not first:
            first.append(now)
        if now - first[0] >= WARMUP_S * 1e9:
            latencies.append(now - value["wall_ns"])
            seqs.append(value["seq"])

    subscriber = session.declare_subscriber(key, on_sample)
    print("ready", flush=True)
    sys.stdin.readline()
    subscriber.undeclare()
    session.close()
    lat_ms = np.array(latencies, dtype=float) / 1e6
    gaps = int(np.sum(np.diff(np.array(seqs)) - 1)) if len(seqs) > 1 else 0
    result: dict[str, float] = {"samples": len(latencies), "lost": gaps}
    if len(lat_ms):
        result.update(
            p50_ms=float(np.percentile(lat_ms, 50)),
            p99_ms=float(np.percentile(lat_ms, 99)),
            max_ms=float(lat_ms.max()),
        )
    print(json.dumps(result), flush=True)


def _start_subscriber(endpoint: str, key: str) -> subprocess.Popen[str]:
    child = subprocess.Popen(
        [sys.executable, __file__, "--role", "sub", "--connect", endpoint, "--key", key],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    if child.stdout.readline().strip() != "ready":
        raise RuntimeError("subscriber process did not start")
    return child


def _finish_subscriber(child: subprocess.Popen[str]) -> dict[str, Any]:
    time.sleep(0.5)  # let the last samples arrive
    out, _ = child.communicate("stop\n", timeout=60)
    return json.loads(out.strip().splitlines()[-1])


def _wait_matching(publisher_matching: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not publisher_matching() and time.monotonic() < deadline:
        time.sleep(0.01)


# -- phases ----------------------------------------------------------------------------------------
def baseline(
    endpoint: str, rate_hz: float, duration_s: float, payload_bytes: int
) -> dict[str, Any]:
    """Bare Zenoh: a paced loop putting payloads of ``payload_bytes`` stamped just before put."""
    config = bus_config.station_config(None)
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    session = zenoh.open(config)
    publisher = session.declare_publisher(
        "rehab/baseline/state",
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.DROP,
    )
    child = _start_subscriber(endpoint, "rehab/baseline/state")
    # zenoh 1.10's stubs type matching_status as a bool; at run time it is a MatchingStatus.
    _wait_matching(lambda: publisher.matching_status.matching)  # type: ignore[attr-defined]
    pad = "x" * max(
        0, payload_bytes - len(json.dumps({"seq": 0, "wall_ns": time.time_ns(), "pad": ""}))
    )
    period = 1.0 / rate_hz
    n = round(duration_s * rate_hz)
    start = time.perf_counter()
    for seq in range(1, n + 1):
        due = start + seq * period
        while True:
            remaining = due - time.perf_counter()
            if remaining <= 0:
                break
            if remaining > 0.0015:
                time.sleep(remaining - 0.001)
        publisher.put(json.dumps({"seq": seq, "wall_ns": time.time_ns(), "pad": pad}).encode())
    result = _finish_subscriber(child)
    session.close()
    result["sent"] = n
    return result


def bus(endpoint: str, rate_hz: float, duration_s: float) -> dict[str, Any]:
    """The engine in real time with a BusStation publishing every ``1/rate_hz``."""
    engine = Engine(make_device("myoshirt"), seed=0)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "station.json5"
        path.write_text(json.dumps({"listen": {"endpoints": [endpoint]}}))
        station = BusStation(engine, "bench", zenoh_config=str(path), state_rate_hz=rate_hz)
    station.start()
    child = _start_subscriber(endpoint, "rehab/bench/state")
    _wait_matching(lambda: station.has_subscribers)
    engine.start_thread(realtime=True)
    time.sleep(duration_s)
    engine.stop_loop()
    result = _finish_subscriber(child)
    result.update(
        sent=station.samples_published,
        dropped_in_station=station.samples_dropped,
        engine_ticks=engine.seq,
        safety=engine.supervisor.status.state,
        safety_reason=engine.supervisor.status.reason,
    )
    station.close()
    return result


def _state_size() -> int:
    engine = Engine(make_device("myoshirt"), seed=0)
    return len(encode(state_payload(engine.tick(), 1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--duration", type=float, default=60.0, help="seconds per phase (default 60)"
    )
    parser.add_argument("--rate", type=float, default=1000.0, help="state rate [Hz] (default 1000)")
    parser.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        help="sys.setswitchinterval for the station process [s] (default: Python's, 0.005)",
    )
    parser.add_argument("--role", choices=["main", "sub"], default="main", help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    parser.add_argument("--key", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "sub":
        subscribe(args.connect, args.key)
        return
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    size = _state_size()
    print(
        f"state payload {size} B, {args.rate:g} Hz, {args.duration:g} s per phase "
        f"(first {WARMUP_S:g} s left out), switch interval {sys.getswitchinterval() * 1e3:g} ms"
    )
    base = baseline(f"tcp/127.0.0.1:{_free_port()}", args.rate, args.duration, size)
    station = bus(f"tcp/127.0.0.1:{_free_port()}", args.rate, args.duration)
    print(f"{'':28}{'p50 [ms]':>10}{'p99 [ms]':>10}{'max [ms]':>10}{'samples':>10}{'lost':>7}")
    for name, r in (("bare zenoh pub -> sub", base), ("engine tick -> subscriber", station)):
        print(
            f"{name:28}{r.get('p50_ms', float('nan')):10.3f}{r.get('p99_ms', float('nan')):10.3f}"
            f"{r.get('max_ms', float('nan')):10.3f}{r['samples']:10d}{r['lost']:7d}"
        )
    if "p50_ms" in base and "p50_ms" in station:
        print(
            f"ratio bus / bare: p50 {station['p50_ms'] / base['p50_ms']:.2f}, "
            f"p99 {station['p99_ms'] / base['p99_ms']:.2f}, max {station['max_ms'] / base['max_ms']:.2f}"
        )
    print(
        f"station: {station['sent']} samples published, {station['dropped_in_station']} dropped in the "
        f"station, {station['engine_ticks']} engine ticks, safety {station['safety']}"
        + (f" ({station['safety_reason']})" if station["safety_reason"] else "")
    )


if __name__ == "__main__":
    main()
