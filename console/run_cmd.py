"""``rehab run FILE --out DIR``: run a protocol headless and write its results, report and recording."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from console.stopping import unless_interrupted
from protocols.schema import ProtocolError

if TYPE_CHECKING:
    from protocols.runner import ConditionError


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run a protocol file headless (faster than real time)"
    )
    parser.add_argument(
        "protocol", type=Path, help="protocol TOML file, e.g. protocols/myoshirt_testbench.toml"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: runs/<the file's name without .toml>)",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=max(1, min(2, os.cpu_count() or 1)),
        help="parallel processes (default: 2, or 1 on a one-core machine)",
    )
    parser.add_argument(
        "--only",
        action="append",
        default=None,
        help="run only conditions whose id starts with this (repeatable)",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="print the full traceback when a condition fails while it runs",
    )
    parser.set_defaults(handler=_run)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt: the run stops the
    same way (no further condition, the running ones interrupted, no results)."""


def _raise_terminated(signum: int, frame: object) -> None:
    # A second SIGTERM ends the process at once; its workers end with it (their initializer).
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise _Terminated


def _run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        print(f"error: --jobs must be 1 or more, got {args.jobs}", file=sys.stderr)
        return 2
    # The runner's libraries take most of a second to load; a SIGINT meanwhile ends the
    # command before anything starts.
    loaded = unless_interrupted(_load_runner)
    if loaded is None:
        print("interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    tqdm, ConditionError, run_protocol = loaded

    out = args.out or Path("runs") / args.protocol.stem
    unusable = _unusable_output_folder(out)
    if unusable is not None:
        print(f"error: --out {out}: {unusable}", file=sys.stderr)
        return 2
    # Shown after the file's checks (about a second), so a refused file prints its error alone.
    bar = tqdm(total=None, unit="condition", desc=args.protocol.stem, file=sys.stderr, delay=3.0)

    def progress(done: int, total: int, condition_id: str) -> None:
        bar.total = total
        bar.set_postfix_str(condition_id)
        bar.update(1)

    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        run_protocol(args.protocol, out, jobs=args.jobs, progress=progress, only=args.only)
    except ProtocolError as exc:
        bar.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ConditionError as exc:
        bar.close()
        _report_failure(exc, args.debug)
        return 1
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            raise  # the reader of the output has gone: the command line's own handling
        # The disk, not the protocol: full, or the folder taken away while the run wrote.
        bar.close()
        print(f"error: cannot write the run's output in {out}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        bar.close()
        parts = out / "parts"
        kept = sorted(parts.glob("*.mcap")) if parts.is_dir() else []
        where = f"; the recordings of the conditions run so far are in {parts}" if kept else ""
        print(f"interrupted: no results written{where}", file=sys.stderr)
        return 128 + (signal.SIGTERM if isinstance(exc, _Terminated) else signal.SIGINT)
    finally:
        signal.signal(signal.SIGTERM, previous)
    bar.close()
    print(f"results: {out / 'results.json'}")
    print(f"report:  {out / 'report.md'}")
    print(f"recording: {out / 'recording.mcap'}")
    return 0


def _load_runner() -> tuple[Any, type[ConditionError], Callable[..., dict[str, Any]]]:
    """The progress bar and the runner (imported here: numpy, MuJoCo and scipy take most of
    a second, which the other subcommands need not wait for)."""
    from tqdm import tqdm

    from protocols.runner import ConditionError, run_protocol

    return tqdm, ConditionError, run_protocol


def _unusable_output_folder(out: Path) -> str | None:
    """Why ``out`` cannot be the output folder (checked before the file, so that nothing
    runs for an hour to fail at its end), or None. Nothing is created here."""
    if out.exists():
        if not out.is_dir():
            return "exists and is not a folder"
        return None if os.access(out, os.W_OK | os.X_OK) else "is not writable"
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot be created: {parent} is not writable"
    return None


def _report_failure(exc: ConditionError, debug: bool) -> None:
    """One line naming the failed condition; the traceback only with ``--debug``."""
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    print(f"error: {exc}", file=sys.stderr)
    if not debug:
        print("(run again with --debug for the traceback)", file=sys.stderr)
