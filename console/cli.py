"""The ``rehab`` command line: one entry point, one subcommand per job.

Each job's module contributes its own subcommand through ``add_parser(subparsers)`` and a
handler it sets with ``parser.set_defaults(handler=...)``; a module whose optional
dependencies are missing simply does not register.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

from console.pipe import discard_stdout
from console.stopping import unless_interrupted

# Modules that provide subcommands, in help order.
_SUBCOMMAND_MODULES = (
    "console.run_cmd",
    "console.serve",
    "console.bus.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rehab",
        description="Simulated upper-limb rehabilitation devices: protocols, therapist console, Zenoh bus.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and exc.name.startswith(name.rsplit(".", 1)[0]):
                continue  # that job is not part of this build
            raise
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # The subcommands' libraries load for about a second; a SIGINT meanwhile ends the command
    # before anything starts, however the process was started.
    parser = unless_interrupted(build_parser)
    if parser is None:
        print("interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    # From here Ctrl-C raises KeyboardInterrupt whatever the parent set (every subcommand
    # stops on SIGINT; those that run on install their own handler).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return int(handler(args) or 0)
    except BrokenPipeError:
        # The reader of the output has gone (``rehab sub --json | head``): that ends the job,
        # which has closed what it opened on the way out. No traceback; the status a tool
        # killed by SIGPIPE reports, so that a pipeline under ``pipefail`` sees the cut.
        discard_stdout()
        return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
