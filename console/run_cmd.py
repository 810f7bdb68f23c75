"""``rehab run FILE --out DIR``: run a protocol headless and write its results, report and recording."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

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
        "--out", type=Path, default=None, help="output folder (default: runs/<protocol name>)"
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
    from tqdm import tqdm

    from protocols.runner import ConditionError, run_protocol

    out = args.out or Path("runs") / args.protocol.stem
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


def _report_failure(exc: ConditionError, debug: bool) -> None:
    """One line naming the failed condition; the traceback only with ``--debug``."""
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    print(f"error: {exc}", file=sys.stderr)
    if not debug:
        print("(run again with --debug for the traceback)", file=sys.stderr)
