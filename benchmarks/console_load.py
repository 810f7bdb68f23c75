"""Console under load: tick lateness of the 1 kHz loop with browser clients, their update rates, memory.

Starts what ``rehab serve`` runs (in this process, bus off), starts a session, connects N headless
Chromium clients (Debian's ``/usr/bin/chromium`` through Playwright) with the plots running, then
prints the loop's tick lateness (p50, p99, max) over ``--duration`` seconds, the websocket
update frames per second each client receives (scene and plot updates arrive in these frames),
and the server's resident memory at the start and the end of a ``--soak`` period.

    python benchmarks/console_load.py [--clients 3] [--duration 60] [--soak 600] [--device myoshirt]

The clients run on the same machine as the server and render the 3D scene in software
(no GPU), so on a small machine they compete with the loop for CPU; ``--clients 0`` gives the
server's own baseline.
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
from playwright.sync_api import sync_playwright

from console.serve import start_services

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LatenessProbe:
    """Wraps ``engine.tick`` to record the lateness the pacer hands it [s]."""

    def __init__(self, engine: object, capacity: int) -> None:
        self.values = np.zeros(capacity)
        self.count = 0
        self.recording = False
        original = engine.tick  # type: ignore[attr-defined]

        def tick(late_s: float = 0.0):  # type: ignore[no-untyped-def]
            if self.recording and self.count < capacity:
                self.values[self.count] = late_s
                self.count += 1
            return original(late_s)

        engine.tick = tick  # type: ignore[attr-defined]

    def summary_ms(self) -> tuple[float, float, float]:
        v = self.values[: self.count] * 1e3
        return float(np.percentile(v, 50)), float(np.percentile(v, 99)), float(v.max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=3)
    parser.add_argument("--duration", type=float, default=60.0, help="lateness window [s]")
    parser.add_argument("--soak", type=float, default=600.0, help="memory growth window [s]")
    parser.add_argument("--device", default="myoshirt")
    args = parser.parse_args()

    data_dir = Path(tempfile.mkdtemp(prefix="rehab-bench-"))
    services = start_services(device=args.device, port=_free_port(), data_dir=data_dir, bus=False)
    process = psutil.Process()
    probe = LatenessProbe(services.engine, int(args.duration * 1000) + 1000)
    frames = [0] * args.clients
    lock = threading.Lock()
    try:
        services.engine.submit({"op": "start"}, source="benchmark")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            pages = []
            for i in range(args.clients):

                def on_ws(ws, index=i):  # type: ignore[no-untyped-def]
                    def on_frame(_payload):  # type: ignore[no-untyped-def]
                        with lock:
                            frames[index] += 1

                    ws.on("framereceived", on_frame)

                page = browser.new_context().new_page()
                page.on("websocket", on_ws)
                page.goto(services.url or "")
                pages.append(page)
            time.sleep(5.0)  # clients load the scene and the plots
            rss_start = process.memory_info().rss
            with lock:
                start_frames = list(frames)
            probe.recording = True
            t0 = time.monotonic()
            while time.monotonic() - t0 < args.duration:
                for page in pages:
                    page.wait_for_timeout(50)  # keep Playwright's event loop serving callbacks
                if not pages:
                    time.sleep(0.05)
            probe.recording = False
            elapsed = time.monotonic() - t0
            with lock:
                rates = [(f - s) / elapsed for f, s in zip(frames, start_frames, strict=True)]
            p50, p99, worst = probe.summary_ms()
            print(f"device {args.device}, {args.clients} browser clients, {elapsed:.0f} s")
            print(
                f"tick lateness: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {worst:.3f} ms ({probe.count} ticks)"
            )
            print("update frames per client [1/s]: " + ", ".join(f"{r:.1f}" for r in rates))
            soak_left = max(0.0, args.soak - args.duration)
            t1 = time.monotonic()
            while time.monotonic() - t1 < soak_left:
                for page in pages:
                    page.wait_for_timeout(200)
                if not pages:
                    time.sleep(0.2)
            rss_end = process.memory_info().rss
            print(
                f"server RSS: {rss_start / 2**20:.0f} MiB with the clients connected, "
                f"{rss_end / 2**20:.0f} MiB after {args.soak:.0f} s "
                f"(growth {(rss_end - rss_start) / 2**20:+.1f} MiB)"
            )
            print(f"load average: {psutil.getloadavg()[0]:.1f} on {psutil.cpu_count()} cores")
            browser.close()
    finally:
        services.close()


if __name__ == "__main__":
    main()
