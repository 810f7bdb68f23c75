"""``rehab serve``: the engine paced to real time, the therapist console, the Zenoh bus.

Starts, in this order: the profile store and session recorder in the data directory, the
engine (1 kHz, paced to the wall clock), the bus station if ``console.bus.station`` is part
of the build, and the browser console unless ``--no-ui``. Prints the console's URL and runs
until Ctrl-C or SIGTERM, then stops the device, closes the open session and its recording,
closes the bus and frees the port.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import ipaddress
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from console.pipe import discard_stdout
from console.profiles import ProfileStore
from console.stopping import StopRequest
from console.ui.session import SessionManager
from sim.control.raupex_exercises import load_exercises
from sim.devices import DEVICE_NAMES, Device, make_device
from sim.engine import Engine

log = logging.getLogger(__name__)

DEFAULT_STATION = "station1"
GIL_SWITCH_INTERVAL_S = 0.0005
"""The engine shares the interpreter with the console's threads; Python's default 5 ms
switch interval would let a console thread hold the GIL for five 1 ms periods. 0.5 ms keeps
a tick's wait for the GIL within one period, so the loop keeps real time."""
ENGINE_RT_PRIORITY = 20
"""``SCHED_FIFO`` priority of the engine thread where the process may use real-time priority
(root, ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``). The loop is paced to the wall clock, and
on a busy machine (a browser on the same cores) the OS preempts even a nice -10 thread for
tens of milliseconds: a bare 1 kHz loop at nice -10 is 11-31 ms late at p99
under one software-rendering browser on two cores, at ``SCHED_FIFO`` 0.04 ms."""
SERVICE_RT_PRIORITY = 10
"""``SCHED_RR`` priority, below the engine's, of the threads the services start (console,
websocket server, session recorder, bus). The engine shares the interpreter lock with them: a
thread the OS preempts while it holds the lock stops the engine with it, whatever the engine's
own priority (measured: the engine alone at ``SCHED_FIFO`` was still 4-32 ms late at p99;
with these threads at ``SCHED_RR`` too, 1.3-2.3 ms, docs/console.md). The thread that starts
the services keeps its own priority."""
ENGINE_NICE = -10
"""Fallback without the right to real-time priority: the engine thread's nice value, where
the process may lower it; otherwise it runs at normal priority."""


def default_data_dir() -> Path:
    """``$REHAB_DATA_DIR``, else ``$XDG_DATA_HOME/rehab``, else ``~/.local/share/rehab``."""
    if os.environ.get("REHAB_DATA_DIR"):
        return Path(os.environ["REHAB_DATA_DIR"])
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "rehab"


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--state-rate must be a number of Hz, got {text!r}"
        ) from None
    if not (0.0 < value <= 1000.0):
        raise argparse.ArgumentTypeError(f"--state-rate must be within 0..1000 Hz, got {value:g}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port must be an integer, got {text!r}") from None
    if not (0 <= value <= 65535):
        raise argparse.ArgumentTypeError(f"--port must be within 0..65535, got {value}")
    return value


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve", help="run a device in real time with the browser console and the Zenoh bus"
    )
    parser.add_argument(
        "--device",
        choices=DEVICE_NAMES,
        default="myoshirt",
        help="device to run (default myoshirt)",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve the console on (default 127.0.0.1, loopback)",
    )
    parser.add_argument(
        "--port", type=_port, default=8080, help="console port (default 8080; 0 picks a free one)"
    )
    parser.add_argument(
        "--station",
        default=DEFAULT_STATION,
        help=f"station name for the bus and sessions (default {DEFAULT_STATION})",
    )
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="profiles, sessions and recordings (default ~/.local/share/rehab)",
    )
    parser.add_argument("--no-ui", action="store_true", help="run only the engine and the bus")
    parser.add_argument(
        "--zenoh-config", type=Path, default=None, help="Zenoh configuration file for the bus"
    )
    parser.add_argument(
        "--bus-commands", action="store_true", help="accept commands from the bus (off by default)"
    )
    parser.add_argument(
        "--exercise-library",
        type=Path,
        default=None,
        help="RAUPEX exercise library of your own, in the format of assets/raupex/exercises.toml "
        "(default: that file)",
    )
    parser.add_argument(
        "--state-rate",
        type=_rate,
        default=200.0,
        help="bus state publication rate [Hz] (default 200)",
    )
    parser.set_defaults(handler=_serve)


def device_factory(exercise_library: Path | None) -> Callable[[str], Device]:
    """Builds devices by name, RAUPEX with ``exercise_library`` if one is given (checked now)."""
    if exercise_library is None:
        return make_device
    load_exercises(exercise_library)  # ExerciseFileError (a ValueError) names what is wrong

    def build(name: str) -> Device:
        if name == "raupex":
            return make_device(name, exercise_file=exercise_library)
        return make_device(name)

    return build


@dataclass
class Services:
    """Everything ``rehab serve`` runs, for an orderly shutdown (and for tests)."""

    engine: Engine
    store: ProfileStore
    sessions: SessionManager
    app: Any = None
    bus: Any = None

    @property
    def url(self) -> str | None:
        return None if self.app is None else self.app.url

    def close(self) -> None:
        """Stop motion, close the session and its recording, the bus, the console, the loop.

        Every step runs even if one before it fails (the failure is logged): a console that
        fails to close must not leave the bus open or the recording unfinished.
        """
        self.sessions.end_reason = "shutdown"
        _attempt("stopping the device", lambda: self.engine.submit({"op": "stop"}, source="serve"))
        deadline = time.monotonic() + 1.0
        while self.engine.run_state != "idle" and time.monotonic() < deadline:
            time.sleep(0.005)
        if self.app is not None:
            _attempt("closing the console", self.app.close)
        if self.bus is not None:
            _attempt("closing the bus", self.bus.close)
        _attempt("writing the session's last samples", lambda: self.sessions.flush(timeout_s=2.0))
        _attempt("stopping the loop", self.engine.stop_loop)
        _attempt("closing the session", lambda: self.sessions.close("shutdown"))
        _attempt("closing the profile store", self.store.close)
        gc.unfreeze()  # the process's collector as it was (several services may run in tests)


def _attempt(what: str, step: Callable[[], object]) -> None:
    """Run one shutdown step; log its failure instead of skipping the steps after it."""
    try:
        step()
    except Exception:
        log.exception("%s failed", what)


def start_services(
    *,
    device: str = "myoshirt",
    host: str = "127.0.0.1",
    port: int = 8080,
    station: str = DEFAULT_STATION,
    data_dir: Path | None = None,
    ui: bool = True,
    zenoh_config: Path | None = None,
    bus_commands: bool = False,
    state_rate_hz: float = 200.0,
    realtime: bool = True,
    bus: bool = True,
    exercise_library: Path | None = None,
) -> Services:
    """Start what ``rehab serve`` runs and return it (the caller calls ``close``).

    ``exercise_library`` replaces RAUPEX's shipped exercise library; a file that does not load
    raises ValueError with its own error (file, exercise, field) before anything starts.
    """
    data_dir = data_dir or default_data_dir()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    factory = device_factory(exercise_library)
    engine = Engine(factory(device), seed=0, device_factory=factory)
    store = ProfileStore(data_dir)
    sessions = SessionManager(engine, store, data_dir, station)
    services = Services(engine, store, sessions)
    # Threads inherit their creator's scheduling: those started here get the services' priority.
    with _service_priority() if realtime else contextlib.nullcontext():
        sessions.start()
        try:
            if ui:
                from console.ui.app import ConsoleApp

                if not _is_loopback(host):
                    log.warning(
                        "console on %s, beyond this computer: it has no login, so anyone who "
                        "reaches this address can operate the device (to view it from another "
                        "computer, keep loopback and forward the port over ssh -L)",
                        host,
                    )

                services.app = ConsoleApp(
                    engine, store, sessions, host=host, port=port, station=station
                )
            # Sleeping right up to each tick (no spin) leaves the interpreter lock to the
            # console's websocket loop and the bus for most of every period.
            engine.start_thread(realtime=realtime, spin_s=0.0)
            if realtime:
                _raise_engine_priority(engine)
            if ui:
                services.app.start()
            if bus:
                services.bus = _start_bus(
                    engine, station, zenoh_config, state_rate_hz, bus_commands, required=not ui
                )
        except BaseException:
            services.close()
            raise
    if realtime:
        _freeze_long_lived_objects()
    return services


def _is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or a name) is this computer's loopback only."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name: it may resolve to any interface


def _freeze_long_lived_objects() -> None:
    """Leave what start-up built out of the cyclic garbage collector's full passes.

    A full collection (the oldest generation) holds the interpreter lock while it walks every
    tracked object, and the engine shares that lock with the console. After start-up that is
    about 140 000 objects (models, viser, numpy, the console): one full pass took 58-90 ms
    here, longer than any device's deadline. An allocation burst sets one off; a browser
    opening the console for the first time during a session did (viser reads its icon archive
    for the first panel): the loop was 60-91 ms late. Frozen (``gc.freeze``), start-up's
    objects are never walked again, and a full pass walks the few thousand made since (2 400
    after switching through all three devices). The cost: an object frozen here that later
    becomes garbage in a reference cycle stays allocated. Measured: after 12 device switches
    none of the replaced devices was still alive; reference counting frees them.
    """
    gc.collect()
    gc.freeze()


@contextlib.contextmanager
def _service_priority() -> Iterator[None]:
    """Run the block with the calling thread at ``SCHED_RR`` ``SERVICE_RT_PRIORITY`` (where
    allowed), so that the threads it starts inherit it; the caller's own policy is restored."""
    previous = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(SERVICE_RT_PRIORITY))
        raised = True
    except OSError:
        raised = False  # no right to real-time priority: the threads run at normal priority
    try:
        yield
    finally:
        if raised:
            os.sched_setscheduler(0, *previous)


def _raise_engine_priority(engine: Engine) -> None:
    """Put the engine's loop thread at ``SCHED_FIFO`` ``ENGINE_RT_PRIORITY``, else at nice
    ``ENGINE_NICE``, and log which it got."""
    thread_id = engine.loop_thread_id
    if thread_id is None:
        return
    try:
        os.sched_setscheduler(thread_id, os.SCHED_FIFO, os.sched_param(ENGINE_RT_PRIORITY))
        log.info("engine thread at real-time priority (SCHED_FIFO %d)", ENGINE_RT_PRIORITY)
        return
    except OSError:
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, thread_id, ENGINE_NICE)
        log.info("engine thread at nice %d (no right to real-time priority)", ENGINE_NICE)
    except OSError:
        log.info("engine thread at normal priority (no right to raise it)")


def _start_bus(
    engine: Engine,
    station: str,
    zenoh_config: Path | None,
    state_rate_hz: float,
    commands: bool,
    required: bool = False,
) -> Any:
    """The bus station, started; None where it could not open and is not ``required``.

    Raises:
        ValueError: a configuration the bus refuses.
        OSError: the bus could not open and is ``required`` (without the console it is the
            server's only interface: a server nobody can reach must not run on in silence).
    """
    try:
        from console.bus.station import BusStation
    except ImportError:
        log.info("no Zenoh bus in this build")
        return None
    bus = BusStation(
        engine,
        station,
        zenoh_config=None if zenoh_config is None else str(zenoh_config),
        state_rate_hz=state_rate_hz,
        commands_enabled=commands,
    )
    try:
        bus.start()
    except ValueError:
        raise  # a configuration the bus refuses (e.g. an unsecured command channel): fatal
    except Exception as exc:
        with contextlib.suppress(Exception):
            bus.close()
        if required:
            raise OSError(
                f"Zenoh bus not started: {exc}; with --no-ui the bus is the only interface "
                "(another station on this computer? give each its own --zenoh-config "
                "endpoint, or connect both to a router, docs/bus.md)"
            ) from None
        # The bus could not open (e.g. its endpoint is taken): the console still works.
        log.warning("Zenoh bus not started: %s", exc)
        return None
    return bus


def _serve(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        print(f"error: --zenoh-config {args.zenoh_config} is not a file", file=sys.stderr)
        return 2
    # Ctrl-C and SIGTERM only request the stop: one arriving while the services start or
    # close does not cut that short (a session's recording is closed whatever comes).
    with StopRequest((signal.SIGINT, signal.SIGTERM)) as stop:
        try:
            services = start_services(
                device=args.device,
                host=args.host,
                port=args.port,
                station=args.station,
                data_dir=args.data_dir,
                ui=not args.no_ui,
                zenoh_config=args.zenoh_config,
                bus_commands=args.bus_commands,
                state_rate_hz=args.state_rate,
                exercise_library=args.exercise_library,
            )
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1 if isinstance(exc, OSError) else 2
        try:
            if services.url is not None:
                _say(f"console: {services.url}")
            else:
                _say("console: disabled (--no-ui)")
            _say(f"data: {services.store.data_dir}")
            while not stop.wait(0.5):
                pass
        finally:
            try:
                _say("stopping...")
            finally:
                services.close()
    return 0


def _say(line: str) -> None:
    """Print a line of ``rehab serve``'s output; a reader that has gone does not stop it.

    ``rehab serve | head -1`` closes the pipe after the first line. The next print would raise
    BrokenPipeError, and one raised on the way out skipped the shutdown: the process hung with
    the loop still running. The rest of the output goes to /dev/null instead.
    """
    try:
        print(line, flush=True)
    except BrokenPipeError:
        discard_stdout()
