"""``rehab sub | record | cmd | status | router``: the bus from the command line.

- ``rehab sub [KEYEXPR]``: a compact table of the latest values per station with the sample rate
  and the samples lost (from ``seq`` gaps), events as lines (time, station, kind, data), or
  ``--json`` lines, one per sample.
- ``rehab record OUT.mcap``: state and events of every station into MCAP (JSON + JSON schemas).
- ``rehab cmd '<json>'``: one command; prints the reply; exit 1 when the station rejected it, 2
  when no reply came from the station (none there, channel off or hidden, timed out).
- ``rehab status [--station NAME]``: each station's status (a query), one JSON line each.
- ``rehab router``: a Zenoh router that stations and clients of several hosts meet at.

Every client takes ``--connect ENDPOINT`` (default tcp/127.0.0.1:7447) and ``--zenoh-config
FILE`` (e.g. docs/zenoh/viewer.json5 with the viewer's credentials). A bad option, a bad
endpoint or no session ends the tool with one line on standard error and status 2.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import queue
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

import zenoh

from console.bus import config as bus_config
from console.bus.client import (
    BusConnectError,
    StreamStats,
    alive_stations,
    ask_status,
    decode,
    exchange_command,
    open_session,
)
from console.bus.keys import (
    ALL_ALIVE,
    ALL_EVENT,
    ALL_STATE,
    BusConfigError,
    StationKeys,
    station_of,
)
from console.bus.recorder import BusRecorder, RecorderError, check_settings
from console.stopping import StopRequest


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sub``, ``record``, ``cmd`` and ``router``."""

    def client_options(parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--connect",
            action="append",
            metavar="ENDPOINT",
            help=(
                "endpoint of a station or router (repeatable; default "
                f"{bus_config.DEFAULT_ENDPOINT} or the --zenoh-config file's)"
            ),
        )
        parser.add_argument(
            "--zenoh-config",
            metavar="FILE",
            help="Zenoh JSON5 client configuration (credentials, TLS)",
        )

    sub = subparsers.add_parser("sub", help="show the latest state of every station on the bus")
    sub.add_argument(
        "keyexpr", nargs="?", default=ALL_STATE, metavar="KEYEXPR", help=f"default {ALL_STATE}"
    )
    client_options(sub)
    sub.add_argument("--json", action="store_true", help="print each sample as a JSON line instead")
    sub.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    sub.add_argument("--count", type=int, metavar="N", help="stop after N samples (and events)")
    sub.add_argument(
        "--interval",
        type=float,
        default=0.5,
        metavar="S",
        help="table refresh period (default 0.5)",
    )
    sub.set_defaults(handler=run_sub)

    record = subparsers.add_parser("record", help="record state and events of the bus to MCAP")
    record.add_argument("out", metavar="OUT.mcap")
    client_options(record)
    record.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: until killed)"
    )
    record.add_argument("--station", metavar="NAME", help="record only this station")
    record.add_argument(
        "--flush-interval",
        type=float,
        default=0.5,
        metavar="S",
        help="longest time a sample stays off the disk",
    )
    record.set_defaults(handler=run_record)

    cmd = subparsers.add_parser("cmd", help="send one command to a station")
    cmd.add_argument("command", metavar="JSON", help='e.g. \'{"op": "estop"}\'')
    cmd.add_argument("--station", metavar="NAME", help="default: the only station alive")
    client_options(cmd)
    cmd.add_argument(
        "--timeout", type=float, default=2.0, metavar="S", help="reply timeout (default 2)"
    )
    cmd.set_defaults(handler=run_cmd)

    status = subparsers.add_parser("status", help="ask stations for their status (a query)")
    status.add_argument("--station", metavar="NAME", help="default: every station alive")
    client_options(status)
    status.add_argument(
        "--timeout", type=float, default=2.0, metavar="S", help="reply timeout (default 2)"
    )
    status.set_defaults(handler=run_status)

    router = subparsers.add_parser("router", help="run a Zenoh router for several stations")
    router.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; default {bus_config.DEFAULT_ENDPOINT})",
    )
    router.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 router configuration")
    router.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: until killed)"
    )
    router.set_defaults(handler=run_router)


# -- shared ---------------------------------------------------------------------------------------
def _fail(message: str, code: int = 2) -> int:
    print(f"rehab: {message}", file=sys.stderr)
    return code


def _positive(name: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise BusConfigError(f"--{name} must be a positive number, got {value}")


def _positive_count(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise BusConfigError(f"--{name} must be a positive whole number, got {value}")


def _open(args: argparse.Namespace) -> zenoh.Session:
    """The client session of ``--connect`` and ``--zenoh-config``.

    Raises:
        BusConfigError: a bad ``--connect`` value or configuration file.
        BusConnectError: no session.
    """
    bus_config.check_endpoints(args.connect, "--connect")
    return open_session(args.connect, args.zenoh_config)


def _deadline(duration_s: float | None) -> float:
    return math.inf if duration_s is None else time.monotonic() + duration_s


# -- sub ------------------------------------------------------------------------------------------
_CELL_CHARS = 40


def _fmt(value: Any) -> str:
    text = _text(value)
    return text if len(text) <= _CELL_CHARS else text[: _CELL_CHARS - 3] + "..."


def _text(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, Mapping):
        return " ".join(f"{k}={_text(v)}" for k, v in value.items())
    return str(value)


def _event_value(value: Any) -> str:
    """A value of an event's data: plain words as they are, anything else as JSON, so that a
    reason with spaces still reads as one value."""
    if isinstance(value, str) and value and not any(c.isspace() or c in '="' for c in value):
        return value
    if isinstance(value, float) and not isinstance(value, bool):
        return _text(value)
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False)


def render_event(key: str, event: Mapping[str, Any]) -> str:
    """One event as a line: wall-clock time, station, simulated time, kind, ``name=value`` data."""
    wall_ns = event.get("wall_ns")
    if isinstance(wall_ns, int) and not isinstance(wall_ns, bool):
        stamp = time.strftime("%H:%M:%S", time.localtime(wall_ns / 1e9))
        stamp += f".{wall_ns // 1_000_000 % 1000:03d}"
    else:
        stamp = "--:--:--.---"
    station = event.get("station") or station_of(key) or key
    t = event.get("t")
    sim = f"t={t:.3f}" if isinstance(t, (int, float)) and not isinstance(t, bool) else "t=-"
    data = event.get("data")
    fields = (
        " ".join(f"{name}={_event_value(value)}" for name, value in data.items())
        if isinstance(data, Mapping)
        else ""
    )
    return "  ".join(
        part for part in (stamp, str(station), sim, str(event.get("kind", "?")), fields) if part
    )


def render_table(
    stats: Mapping[str, StreamStats], now_s: float, alive: set[str] | None = None
) -> str:
    """Rows of fields, one column per station: rate, drops, then the latest sample's values."""
    stations = sorted(stats)
    if not stations:
        return "(no samples yet)"
    rows: list[tuple[str, list[str]]] = [
        ("rate_hz", [f"{stats[s].rate_hz(now_s):.1f}" for s in stations]),
        ("drops", [str(stats[s].drops) for s in stations]),
    ]
    if alive is not None:
        rows.append(("alive", ["yes" if s in alive else "no" for s in stations]))
    names: list[str] = []
    for s in stations:
        for name in stats[s].latest:
            if name not in names and name not in ("actuators", "safety"):
                names.append(name)
    for s in stations:
        for name in stats[s].latest.get("actuators", {}) or {}:
            if f"actuators.{name}" not in names:
                names.append(f"actuators.{name}")
    names.insert(names.index("run_state") + 1 if "run_state" in names else 0, "safety")
    for name in names:
        cells = []
        for s in stations:
            latest = stats[s].latest
            if name == "safety":
                safety = latest.get("safety") or {}
                reason = safety.get("reason")
                cells.append(
                    _fmt(f"{safety.get('state', '-')}" + (f" ({reason})" if reason else ""))
                )
            elif name.startswith("actuators."):
                actuators = latest.get("actuators") or {}
                actuator = name.split(".", 1)[1]
                cells.append(_fmt(actuators[actuator]) if actuator in actuators else "-")
            else:
                cells.append(_fmt(latest[name]) if name in latest else "-")
        rows.append((name, cells))
    width0 = max(len("station"), *(len(name) for name, _ in rows))
    widths = [max(len(s), *(len(cells[i]) for _, cells in rows)) for i, s in enumerate(stations)]
    lines = [
        "station".ljust(width0)
        + "  "
        + "  ".join(s.rjust(w) for s, w in zip(stations, widths, strict=True))
    ]
    for name, cells in rows:
        lines.append(
            name.ljust(width0)
            + "  "
            + "  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True))
        )
    return "\n".join(lines)


_RECENT_EVENTS = 10
"""Events kept under the table on a terminal, when the key expression carries state too."""


def run_sub(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Follow ``KEYEXPR``: the state table, event lines, or JSON lines; 2 on a bad option or
    no session."""
    out = out or sys.stdout
    try:
        _positive("duration", args.duration)
        _positive("interval", args.interval)
        _positive_count("count", args.count)
        try:
            keyexpr = zenoh.KeyExpr(args.keyexpr)
        except zenoh.ZError as exc:
            raise BusConfigError(
                f"KEYEXPR {args.keyexpr!r} is not a key expression: {bus_config.zenoh_reason(exc)}"
            ) from None
        if args.keyexpr.rstrip("/").endswith("/status"):
            raise BusConfigError(
                "a station's status is answered to a query, never published: use `rehab status`"
            )
        shows_state = keyexpr.intersects(zenoh.KeyExpr(ALL_STATE))
        shows_events = keyexpr.intersects(zenoh.KeyExpr(ALL_EVENT))
        if not args.json and not (shows_state or shows_events):
            raise BusConfigError(
                f"the table shows state samples ({ALL_STATE}) and events ({ALL_EVENT}); "
                f"KEYEXPR {args.keyexpr!r} matches neither: add --json to print its samples"
            )
        session = _open(args)
    except (BusConfigError, BusConnectError) as exc:
        return _fail(str(exc))
    inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    alive: set[str] = set()

    def on_alive(sample: zenoh.Sample) -> None:
        name = station_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            alive.add(name)
        else:
            alive.discard(name)

    stats: dict[str, StreamStats] = {}
    received = 0
    deadline = _deadline(args.duration)
    tty = out.isatty()
    # Events under a table that a terminal redraws would be wiped: keep the latest there, and
    # elsewhere (a pipe, a file) print each as it comes, between the tables.
    recent: collections.deque[str] | None = (
        collections.deque(maxlen=_RECENT_EVENTS) if shows_state and tty else None
    )
    if not args.json and not shows_state:
        print(
            f"events on {args.keyexpr}, one line each: time, station, t [s], kind, data",
            file=sys.stderr,
            flush=True,
        )

    def draw(now: float) -> str:
        table = render_table(stats, now, alive)
        if recent:
            table += "\n\nlatest events\n" + "\n".join(recent)
        return table

    try:
        with StopRequest() as stop:
            subscriber = session.declare_subscriber(
                args.keyexpr, lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes()))
            )
            liveliness = session.liveliness().declare_subscriber(ALL_ALIVE, on_alive, history=True)
            next_draw = time.monotonic() + args.interval
            while not stop.is_set() and time.monotonic() < deadline:
                if args.count is not None and received >= args.count:
                    break
                try:
                    key, payload = inbox.get(timeout=0.05)
                except queue.Empty:
                    key = ""
                if key:
                    received += 1
                    value = decode(payload)
                    if args.json:
                        out.write(
                            json.dumps({"key": key, "sample": value}, separators=(",", ":")) + "\n"
                        )
                        out.flush()
                    elif isinstance(value, dict) and key.endswith("/state"):
                        stats.setdefault(station_of(key) or key, StreamStats()).update(
                            value, time.monotonic()
                        )
                    elif isinstance(value, dict) and key.endswith("/event"):
                        line = render_event(key, value)
                        if recent is not None:
                            recent.append(line)
                        else:
                            out.write(line + "\n")
                            out.flush()
                now = time.monotonic()
                if not args.json and shows_state and now >= next_draw:
                    next_draw = now + args.interval
                    out.write(
                        ("\x1b[H\x1b[2J" if tty else "") + draw(now) + "\n" + ("" if tty else "\n")
                    )
                    out.flush()
            if not args.json and shows_state:
                out.write(draw(time.monotonic()) + "\n")
            subscriber.undeclare()
            liveliness.undeclare()
    finally:
        session.close()
    return 0


# -- record ---------------------------------------------------------------------------------------
def run_record(args: argparse.Namespace) -> int:
    """Record until ``--duration``, SIGINT or SIGTERM; 2 on a bad option or no session, which
    leave no file behind (the session opens before the file is made)."""
    try:
        _positive("duration", args.duration)
        _positive("flush-interval", args.flush_interval)
        keys = (
            (StationKeys(args.station).state, StationKeys(args.station).event)
            if args.station
            else (ALL_STATE, ALL_EVENT)
        )
        check_settings(args.out, args.flush_interval)
        session = _open(args)
    except (BusConfigError, RecorderError, BusConnectError) as exc:
        return _fail(str(exc))
    out = Path(args.out)
    existed = out.exists()
    try:
        recorder = BusRecorder(out, flush_interval_s=args.flush_interval)
    except (RecorderError, OSError) as exc:
        session.close()
        return _fail(str(exc))
    inbox: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def on_status(reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            inbox.put((str(reply.ok.key_expr), reply.ok.payload.to_bytes(), time.time_ns()))

    seen: set[str] = set()
    deadline = _deadline(args.duration)
    finished = False
    try:
        with StopRequest() as stop:
            subscribers = [session.declare_subscriber(k, on_sample) for k in keys]
            print(f"recording {', '.join(keys)} to {args.out}", file=sys.stderr, flush=True)
            while not stop.is_set() and time.monotonic() < deadline:
                try:
                    key, payload, stamp = inbox.get(timeout=min(0.1, recorder.flush_interval_s / 2))
                except queue.Empty:
                    recorder.maybe_flush()
                    continue
                station = station_of(key)
                if station and station not in seen:
                    seen.add(station)  # each station's parameters and profile at the start
                    with contextlib.suppress(BusConfigError, zenoh.ZError):  # a foreign key
                        session.get(StationKeys(station).status, on_status, timeout=2.0)
                recorder.write(key, payload, stamp)
            for subscriber in subscribers:
                subscriber.undeclare()
        finished = True
    finally:
        session.close()
        recorder.close()
        if not finished and recorder.messages == 0 and not existed:
            out.unlink(missing_ok=True)  # a recording that failed before its first message
    note = "" if recorder.messages else f" (nothing was published on {', '.join(keys)})"
    print(f"recorded {recorder.messages} messages to {args.out}{note}", file=sys.stderr)
    return 0


# -- cmd ------------------------------------------------------------------------------------------
def _station_session(args: argparse.Namespace) -> zenoh.Session:
    """A session for asking one station (``--station``, checked) or all; ``--timeout`` checked.

    Raises:
        BusConfigError, BusConnectError: a bad option or no session.
    """
    if args.station is not None:
        StationKeys(args.station)
    _positive("timeout", args.timeout)
    return _open(args)


def run_cmd(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Send one command and print the reply: 0 accepted, 1 rejected by the station, 2 no reply
    from the station (or a bad option, no session)."""
    out = out or sys.stdout
    try:
        session = _station_session(args)
    except (BusConfigError, BusConnectError) as exc:
        return _fail(str(exc))
    try:
        station = args.station
        if station is None:
            names = alive_stations(session)
            if len(names) != 1:
                found = ", ".join(names) if names else "none"
                return _fail(f"pick a station with --station (stations alive: {found})")
            station = names[0]
        outcome = exchange_command(session, station, args.command, args.timeout)
    finally:
        session.close()
    out.write(json.dumps(outcome.reply) + "\n")
    if not outcome.answered:
        return 2
    return 0 if outcome.reply.get("ok") is True else 1


def run_status(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Print each station's status as one JSON line; 2 if a station gave none."""
    out = out or sys.stdout
    try:
        session = _station_session(args)
    except (BusConfigError, BusConnectError) as exc:
        return _fail(str(exc))
    try:
        names = [args.station] if args.station else alive_stations(session)
        if not names:
            return _fail("no station alive on the bus")
        missing = []
        for name in names:
            status, why = ask_status(session, name, args.timeout)
            if status is None:
                missing.append(f"no status from {name}: {why}")
            else:
                out.write(json.dumps(status) + "\n")
    finally:
        session.close()
    if missing:
        return _fail("; ".join(missing))
    return 0


# -- router ---------------------------------------------------------------------------------------
def run_router(args: argparse.Namespace) -> int:
    """Run a router until ``--duration``, SIGINT or SIGTERM; 2 when it cannot start."""
    try:
        _positive("duration", args.duration)
        bus_config.check_endpoints(args.listen, "--listen")
        config = bus_config.router_config(args.zenoh_config, args.listen)
        session = zenoh.open(config)
    except BusConfigError as exc:
        return _fail(str(exc))
    except zenoh.ZError as exc:
        return _fail(f"cannot start the router: {bus_config.zenoh_reason(exc)}")
    endpoints = bus_config.describe(bus_config.listen_endpoints(config))
    print(f"router {session.zid()} listening on {endpoints}", flush=True)
    deadline = _deadline(args.duration)
    try:
        with StopRequest() as stop:
            while not stop.is_set() and time.monotonic() < deadline:
                stop.wait(min(0.2, max(0.0, deadline - time.monotonic())))
    finally:
        session.close()
    return 0
