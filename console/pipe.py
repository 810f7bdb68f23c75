"""Standard output whose reader may go away (``rehab sub --json | head -2``)."""

from __future__ import annotations

import os
import sys


def discard_stdout() -> None:
    """Send the rest of standard output to /dev/null after a BrokenPipeError.

    The reader has gone; later writes, and the interpreter's own flush at exit, would raise
    again (the recipe of Python's ``signal`` documentation).
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
