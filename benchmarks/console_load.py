"""Console under load: tick lateness of the 1 kHz loop with browser clients, their update rates, memory.

Starts what ``rehab serve`` runs (in this process, bus off), connects N headless Chromium
clients (Debian's ``/usr/bin/chromium`` through Playwright) with the plots running, then
starts a session. It prints the loop's tick lateness (p50, p99, max) over ``--duration`` seconds,
the websocket update frames per second each client receives (scene and plot updates arrive in
these frames), and the server's resident memory with the clients connected and its growth over
``--soak`` seconds.

    python benchmarks/console_load.py [--clients 3] [--duration 60] [--soak 600] [--device myoshirt]
                                      [--client-nice 0] [--priority serve|nice|fifo]
                                      [--without scene|plots|recording ...] [--no-deadline]
                                      [--join-after S] [--no-gc-freeze] [--gil-switch-ms MS]

The clients are driven from a separate process, as a browser on another machine would be:
Playwright's Python side handles every websocket frame event, and in the server's interpreter
that work would compete for its lock and be counted as the server's lateness. The browsers
still run on this machine and render the 3D scene in software (no GPU), so on a small machine
they compete with the loop for CPU; ``--client-nice N`` starts them at scheduling priority N,
and ``--clients 0`` gives the server's own baseline. To tell the server's share of the lateness
from the machine's, a separate process runs a bare 1 kHz sleep loop (no Python threads, no GIL,
at the engine thread's priority) through the same window; its lateness is the floor any loop on
this machine sees under this load, printed beside the engine's.

To find where the loop's lateness comes from: ``--priority`` ``serve`` keeps the threads as
``rehab serve`` starts them (the engine at ``SCHED_FIFO``, the services' threads at
``SCHED_RR`` where the process may); ``nice`` puts them back at normal priority and the engine
at nice -10 (``rehab serve`` without the right to real-time priority); ``fifo`` is ``nice`` with
the engine alone at ``SCHED_FIFO``. The floor loop runs at the engine's priority.
``--without`` switches off the 3D view's updates, the plots' redraws or the session
recording; ``--no-deadline`` switches the supervisor's deadline check off, so that a trip
does not pause the device part-way through. The run ends with the device's safety state.

``--join-after S`` opens one more browser S seconds into the window, as a second therapist
joining a running session does (with ``--clients 0`` it is the first browser the console
sees); the loop's largest lateness in the ``JOIN_WINDOW_S`` after it is printed beside the
largest before. ``--no-gc-freeze`` starts the services without ``rehab serve``'s collection
and freeze of its start-up objects (``console.serve._freeze_long_lived_objects``), to measure
what they buy; the full garbage collections in the window are counted either way.
``--gil-switch-ms`` replaces ``rehab serve``'s interpreter switch interval
(``console.serve.GIL_SWITCH_INTERVAL_S``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import json
import math
import os
import select
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from console.browser import CHROMIUM, CHROMIUM_ARGS  # noqa: E402

RSS_SAMPLE_S = 60.0
"""Sampling period of the server's resident memory during the soak [s]."""
LOAD_TIME_S = 5.0
"""Time the clients get to load the page, the scene and the plots before measuring [s]."""
JOIN_WINDOW_S = 5.0
"""Window after ``--join-after`` in which the joining browser's cost is looked for [s]: it
loads the page, the scene and the plots within ``LOAD_TIME_S``."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LatenessProbe:
    """Wraps ``engine.tick`` to record how far behind its schedule the real-time loop started
    each tick (``engine.behind_s``) [s]."""

    def __init__(self, engine: object, capacity: int) -> None:
        self.values = np.zeros(capacity)
        self.count = 0
        self.recording = False
        original = engine.tick  # type: ignore[attr-defined]

        def tick(late_s: float = 0.0, timed: bool = False):
            if self.recording and self.count < capacity:
                self.values[self.count] = engine.behind_s  # type: ignore[attr-defined]
                self.count += 1
            return original(late_s, timed)

        engine.tick = tick  # type: ignore[attr-defined]

    def summary_ms(self) -> tuple[float, float, float]:
        v = self.values[: self.count] * 1e3
        return float(np.percentile(v, 50)), float(np.percentile(v, 99)), float(v.max())

    def max_ms(self, start_s: float, end_s: float) -> float:
        """Largest lateness of the ticks recorded between ``start_s`` and ``end_s`` [ms] (a
        tick per millisecond of the window: ticks late by more than 0.1 s are not caught up,
        so the index drifts by at most the time lost to those)."""
        v = self.values[: self.count][round(start_s * 1000) : round(end_s * 1000)]
        return float(v.max() * 1e3) if v.size else math.nan


class CollectorProbe:
    """Records the pauses of the garbage collector's full (oldest-generation) passes [s]."""

    def __init__(self) -> None:
        self.pauses_s: list[float] = []
        self.recording = False
        self._started = 0.0
        gc.callbacks.append(self._callback)

    def _callback(self, phase: str, info: dict[str, int]) -> None:
        if info["generation"] != 2 or not self.recording:
            return
        if phase == "start":
            self._started = time.perf_counter()
        else:
            self.pauses_s.append(time.perf_counter() - self._started)

    def close(self) -> None:
        gc.callbacks.remove(self._callback)


def _cpu_seconds(
    server: psutil.Process, clients: subprocess.Popen[str] | None
) -> tuple[float, float]:
    """CPU time [s] used so far by this process and by the client process tree."""
    times = server.cpu_times()
    own = times.user + times.system
    if clients is None:
        return own, 0.0
    tree = psutil.Process(clients.pid)
    total = 0.0
    for proc in [tree, *tree.children(recursive=True)]:
        with contextlib.suppress(psutil.Error):
            t = proc.cpu_times()
            total += t.user + t.system + t.children_user + t.children_system
    return own, total


def _chromium_executable(nice: int, scratch: Path) -> str:
    """Debian's chromium, or a wrapper that starts it (and so every renderer) at ``nice``."""
    if nice == 0:
        return str(CHROMIUM)
    wrapper = scratch / "chromium-niced"
    wrapper.write_text(f'#!/bin/sh\nexec nice -n {nice} {CHROMIUM} "$@"\n')
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    return str(wrapper)


def sleep_floor(duration_s: float, nice: int, fifo_priority: int | None) -> None:
    """The floor process: a bare 1 kHz sleep loop; prints its lateness p50, p99, max [ms] as JSON.

    ``fifo_priority``: run at this ``SCHED_FIFO`` priority instead of at ``nice``.
    """
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        if fifo_priority is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
    late = np.zeros(round(duration_s * 1000))
    start = time.perf_counter()
    for i in range(late.size):
        due = start + (i + 1) * 1e-3
        remaining = due - time.perf_counter()
        if remaining > 0:
            time.sleep(remaining)
        late[i] = time.perf_counter() - due
    late *= 1e3
    summary = [float(np.percentile(late, 50)), float(np.percentile(late, 99)), float(late.max())]
    print(json.dumps({"floor_ms": summary, "nice": os.getpriority(os.PRIO_PROCESS, 0)}), flush=True)


def run_clients(url: str, count: int, duration_s: float, nice: int) -> None:
    """The client process: open ``count`` pages, report "ready", count frames, hold the pages.

    Protocol on stdout, one JSON object per line: ``{"ready": true}`` once the pages have
    loaded, then ``{"frames_per_s": [...]}`` after ``duration_s``; the pages stay open until
    stdin closes.
    """
    from playwright.sync_api import sync_playwright

    frames = [0] * count
    with sync_playwright() as pw:
        executable = _chromium_executable(nice, Path(tempfile.mkdtemp(prefix="rehab-bench-")))
        browser = pw.chromium.launch(executable_path=executable, args=list(CHROMIUM_ARGS))
        pages = []
        for i in range(count):

            def on_ws(ws, index=i):
                def on_frame(_payload):
                    frames[index] += 1

                ws.on("framereceived", on_frame)

            page = browser.new_context().new_page()
            page.on("websocket", on_ws)
            page.goto(url)
            pages.append(page)
        pages[0].wait_for_timeout(LOAD_TIME_S * 1e3)
        print(json.dumps({"ready": True}), flush=True)
        start = list(frames)
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration_s:
            for page in pages:
                page.wait_for_timeout(50)  # serve Playwright's callbacks
        elapsed = time.monotonic() - t0
        rates = [(f - s) / elapsed for f, s in zip(frames, start, strict=True)]
        print(json.dumps({"frames_per_s": rates}), flush=True)
        # Keep the clients connected (and receiving) until the server side is done.
        while not select.select([sys.stdin], [], [], 0)[0]:  # readable at end of input
            for page in pages:
                page.wait_for_timeout(200)
        browser.close()


def _read_message(child: subprocess.Popen[str], key: str) -> Any:
    assert child.stdout is not None
    for line in child.stdout:
        line = line.strip()
        if line.startswith("{"):
            message = json.loads(line)
            if key in message:
                return message[key]
    raise RuntimeError(f"client process ended without sending {key!r} (exit {child.wait()})")


def _set_priorities(priority: str, engine: Any) -> None:
    """Apply ``--priority`` to the server's threads, starting from what ``rehab serve`` set.

    ``nice``: every thread back at normal priority, the engine at nice ``ENGINE_NICE`` (what
    ``rehab serve`` falls back to without the right to real-time priority); ``fifo``: the same,
    but the engine at ``SCHED_FIFO``. Threads started later inherit their creator's.
    """
    if priority == "serve":
        return
    from console.serve import ENGINE_NICE, ENGINE_RT_PRIORITY

    for tid in (int(name) for name in os.listdir("/proc/self/task")):
        os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    if priority == "fifo":
        os.sched_setscheduler(
            engine.loop_thread_id, os.SCHED_FIFO, os.sched_param(ENGINE_RT_PRIORITY)
        )
    else:
        os.setpriority(os.PRIO_PROCESS, engine.loop_thread_id, ENGINE_NICE)


def _switch_off(parts: Sequence[str]) -> None:
    """Make the console's per-frame work named in ``--without`` do nothing."""
    from console.ui.plots import PlotBoard
    from console.ui.scene import SceneView
    from protocols.recording import McapRecorder

    methods = {
        "scene": (SceneView, "update"),
        "plots": (PlotBoard, "redraw"),
        "recording": (McapRecorder, "write_snapshot"),
    }
    for part in parts:
        cls, name = methods[part]
        setattr(cls, name, lambda *_args, **_kwargs: None)


def _no_deadline(engine: Any) -> None:
    supervisor = engine.supervisor
    supervisor.limits = dataclasses.replace(supervisor.limits, deadline_s=math.inf)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=3)
    parser.add_argument("--duration", type=float, default=60.0, help="lateness window [s]")
    parser.add_argument("--soak", type=float, default=600.0, help="memory growth window [s]")
    parser.add_argument("--device", default="myoshirt")
    parser.add_argument(
        "--client-nice",
        type=int,
        default=0,
        choices=range(0, 20),
        metavar="0..19",
        help="scheduling niceness of the browser clients (0: same priority as the server)",
    )
    parser.add_argument("--priority", choices=("serve", "nice", "fifo"), default="serve")
    parser.add_argument(
        "--without", action="append", default=[], choices=("scene", "plots", "recording")
    )
    parser.add_argument("--no-deadline", action="store_true")
    parser.add_argument(
        "--join-after", type=float, metavar="S", help="open one more browser S s into the window"
    )
    parser.add_argument("--no-gc-freeze", action="store_true")
    parser.add_argument(
        "--gil-switch-ms",
        type=float,
        help="interpreter switch interval [ms] (default: rehab serve's GIL_SWITCH_INTERVAL_S)",
    )
    parser.add_argument("--client-process", metavar="URL", help=argparse.SUPPRESS)
    parser.add_argument("--floor-process", type=int, metavar="NICE", help=argparse.SUPPRESS)
    parser.add_argument("--floor-fifo", type=int, metavar="PRIORITY", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.client_process:
        run_clients(args.client_process, args.clients, args.duration, args.client_nice)
        return
    if args.floor_process is not None:
        sleep_floor(args.duration, args.floor_process, args.floor_fifo)
        return

    import console.serve as serve
    from console.serve import ENGINE_NICE, ENGINE_RT_PRIORITY, start_services

    data_dir = Path(tempfile.mkdtemp(prefix="rehab-bench-"))
    _switch_off(args.without)
    if args.gil_switch_ms is not None:
        serve.GIL_SWITCH_INTERVAL_S = args.gil_switch_ms * 1e-3
    if args.no_gc_freeze:
        serve._freeze_long_lived_objects = lambda: None  # as before the freeze
    services = start_services(device=args.device, port=_free_port(), data_dir=data_dir, bus=False)
    if args.no_deadline:
        _no_deadline(services.engine)
    try:
        _set_priorities(args.priority, services.engine)
    except PermissionError:
        services.close()
        sys.exit(f"--priority {args.priority} needs root or CAP_SYS_NICE")
    process = psutil.Process()
    probe = LatenessProbe(services.engine, int(args.duration * 1000) + 1000)
    collector = CollectorProbe()
    behind: list[float] = []
    services.engine.add_listener(
        lambda e: behind.append(e.data["behind_s"]) if e.kind == "behind_real_time" else None
    )

    def open_clients(count: int, duration_s: float) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [
                sys.executable,
                __file__,
                *("--client-process", services.url or ""),
                *("--clients", str(count), "--duration", str(duration_s)),
                *("--client-nice", str(args.client_nice)),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    child = None
    joined: list[subprocess.Popen[str]] = []
    join_timer = None
    if args.join_after is not None:
        join_timer = threading.Timer(
            args.join_after, lambda: joined.append(open_clients(1, JOIN_WINDOW_S))
        )
    try:
        if args.clients > 0:
            child = open_clients(args.clients, args.duration)
            _read_message(child, "ready")
        else:
            time.sleep(LOAD_TIME_S)
        # As a therapist does: the page is open before Start. A browser connecting while a
        # session runs costs the loop one longer stall (docs/console.md).
        services.engine.submit({"op": "start"}, source="benchmark")
        rss_start = process.memory_info().rss
        floor = subprocess.Popen(
            [
                sys.executable,
                __file__,
                *("--floor-process", str(ENGINE_NICE), "--duration", str(args.duration)),
                *(("--floor-fifo", str(ENGINE_RT_PRIORITY)) if args.priority != "nice" else ()),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        scene_view = services.app.scene_view if services.app is not None else None
        scene_start = scene_view.frames if scene_view is not None else 0
        cpu_start = _cpu_seconds(process, child)
        probe.recording = collector.recording = True
        t0 = time.monotonic()
        if join_timer is not None:
            join_timer.start()
        if child is not None:
            rates = list(_read_message(child, "frames_per_s"))
        else:
            time.sleep(args.duration)
            rates = []
        floor_message = _read_message(floor, "floor_ms")
        probe.recording = collector.recording = False
        elapsed = time.monotonic() - t0
        server_cpu, clients_cpu = (
            (end - start) / elapsed
            for start, end in zip(cpu_start, _cpu_seconds(process, child), strict=True)
        )
        p50, p99, worst = probe.summary_ms()
        f50, f99, fmax = floor_message
        scene_rate = (scene_view.frames - scene_start) / elapsed if scene_view is not None else 0.0
        print(
            f"device {args.device}, {args.clients} browser clients in their own process at nice "
            f"{args.client_nice} (server at nice {os.nice(0)}), {elapsed:.0f} s"
        )
        print(
            f"tick lateness: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {worst:.3f} ms "
            f"({probe.count} ticks)"
        )
        print(
            f"machine floor (bare sleep loop, own process, same window): p50 {f50:.3f} ms, "
            f"p99 {f99:.3f} ms, max {fmax:.3f} ms; engine p99 / floor p99 = {p99 / f99:.1f}"
        )
        print(
            f"CPU over the window, in cores: server {server_cpu:.2f}, browser clients "
            f"{clients_cpu:.2f} (of {psutil.cpu_count()})"
        )
        print(f"scene updates sent [1/s]: {scene_rate:.1f}")
        pauses = collector.pauses_s
        print(
            f"full garbage collections in the window: {len(pauses)}"
            + (f", longest {max(pauses) * 1e3:.1f} ms" if pauses else "")
        )
        if args.join_after is not None:
            join = args.join_after
            after = probe.max_ms(join, join + JOIN_WINDOW_S)
            print(
                f"browser joining at {join:g} s: max lateness {after:.1f} ms in the "
                f"{JOIN_WINDOW_S:g} s after, {probe.max_ms(0.0, join):.1f} ms before; "
                f"start-up objects {'not ' if args.no_gc_freeze else ''}frozen"
            )
        print(
            "websocket frames received per client [1/s]: "
            + (", ".join(f"{r:.1f}" for r in rates) or "-")
        )
        rss = [process.memory_info().rss]
        soak_start = time.monotonic() - elapsed
        while time.monotonic() - soak_start < args.soak:
            time.sleep(min(RSS_SAMPLE_S, max(0.0, args.soak - (time.monotonic() - soak_start))))
            rss.append(process.memory_info().rss)
        rss_end = rss[-1]
        print(
            f"server RSS: {rss_start / 2**20:.0f} MiB with the clients connected, "
            f"{rss_end / 2**20:.0f} MiB after {args.soak:.0f} s "
            f"(growth {(rss_end - rss_start) / 2**20:+.1f} MiB); every {RSS_SAMPLE_S:.0f} s: "
            + " ".join(f"{r / 2**20:.1f}" for r in rss)
        )
        print(f"load average: {psutil.getloadavg()[0]:.1f} on {psutil.cpu_count()} cores")
        print(
            f"real-time factor at the end: {services.engine.real_time_factor or 0.0:.2f}; "
            f"time given up behind real time: {sum(behind):.2f} s in {len(behind)} events"
        )
        safety = services.engine.status()["safety"]
        print(
            f"priority {args.priority}, without {', '.join(args.without) or '-'}, deadline "
            f"{'off' if args.no_deadline else 'on'}; safety at the end: {safety['state']}"
            + (f" ({safety['reason']})" if safety["reason"] else "")
        )
    finally:
        collector.close()
        if join_timer is not None:
            join_timer.cancel()
        for clients in ([child] if child is not None else []) + joined:
            assert clients.stdin is not None
            clients.stdin.close()
            try:
                clients.wait(timeout=30)
            except subprocess.TimeoutExpired:
                clients.kill()
        services.close()


if __name__ == "__main__":
    main()
