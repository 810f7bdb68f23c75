"""The lifetime of a parallel run's worker processes: they end with the run, however it ends.

A process pool's workers wait for work on a queue whose writing end they hold themselves, so
a run's main process that dies (SIGTERM, SIGKILL, the OOM killer) left them waiting for ever.
:func:`init_worker` is the workers' initializer: on Linux the kernel sends them SIGTERM when
the process that started them ends. SIGINT and SIGTERM interrupt the condition a worker runs
(:func:`busy`), so its recording closes; SIGTERM then ends the worker. :func:`interrupt` stops
the conditions still running when a signal interrupted the run's main process only: it sends
their workers the SIGINT a terminal's Ctrl-C would have, so they close their recordings, and
terminates them if they have not ended after a grace period.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Collection, Iterable, Iterator
from concurrent.futures import Future
from concurrent.futures import wait as wait_for
from multiprocessing.process import BaseProcess
from types import FrameType
from typing import Any

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal this process gets when its parent ends (Linux)."""
SETTLE_S = 1.0
"""How long an interrupted run lets its running conditions end by themselves [s] before it
interrupts them: a Ctrl-C from the terminal has reached them too, and they are closing."""
GRACE_S = 5.0
"""How long an interrupted condition may take to close its recording before its worker is
terminated [s]; closing takes well under a second."""
EXIT_TERMINATED = 128 + signal.SIGTERM
"""A worker's exit status when SIGTERM ended it (as a shell reports a process the signal
ended)."""


_busy = False
"""Whether this worker runs a condition now (set by :func:`busy`)."""
_ending = False
"""Whether a SIGTERM asked this worker to end once its condition has closed."""


def init_worker(parent_pid: int) -> None:
    """The pool's initializer: signals interrupt a condition so that its recording closes, and
    the worker ends with the run's main process.

    SIGINT interrupts the condition running (the worker then waits for the pool's shutdown);
    an idle worker ignores it, as interrupted there it would die with a traceback while the
    pool shuts down anyway. SIGTERM interrupts the condition too and ends the worker once the
    recording has closed, at once if idle. On Linux the kernel sends the worker SIGTERM when its
    parent ends.

    Args:
        parent_pid: the run's main process; if it has already gone, this process exits.
    """
    signal.signal(signal.SIGINT, _on_sigint)
    signal.signal(signal.SIGTERM, _on_sigterm)
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        return  # the worker then lives as before; nothing else depends on it
    if os.getppid() != parent_pid:  # the parent ended before the request took effect
        os._exit(EXIT_TERMINATED)


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    if _busy:
        raise KeyboardInterrupt


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    global _ending
    if not _busy:
        os._exit(EXIT_TERMINATED)
    if not _ending:  # a second SIGTERM must not cut the recording's close short
        _ending = True
        raise KeyboardInterrupt


@contextlib.contextmanager
def busy() -> Iterator[None]:
    """Mark this worker as running a condition, which SIGINT and SIGTERM then interrupt; after
    a SIGTERM the worker ends when the condition has closed."""
    global _busy
    _busy = True
    try:
        yield
    finally:
        _busy = False
        if _ending:
            os._exit(EXIT_TERMINATED)


def workers_since(before: Collection[BaseProcess]) -> list[BaseProcess]:
    """This process's children started since ``before`` was taken (``active_children()``)."""
    return [p for p in multiprocessing.active_children() if p not in before]


def interrupt(running: Iterable[Future[Any]], workers: Iterable[BaseProcess]) -> None:
    """Stop the conditions still running after an interruption of the run.

    Waits ``SETTLE_S`` for them to end by themselves, then sends SIGINT to the workers still
    alive, waits ``GRACE_S`` more, and terminates those left.

    Args:
        running: the futures of the conditions handed to the pool and not yet done.
        workers: the pool's worker processes.
    """
    pending = [f for f in running if not f.done()]
    if not pending:
        return
    pending = list(wait_for(pending, timeout=SETTLE_S).not_done)
    alive = [p for p in workers if p.is_alive()]
    if not pending or not alive:
        return
    for process in alive:
        with contextlib.suppress(ProcessLookupError, TypeError):  # gone meanwhile
            os.kill(process.pid, signal.SIGINT)  # type: ignore[arg-type]
    if wait_for(pending, timeout=GRACE_S).not_done:
        # The pool does not say which worker runs which condition; it is shutting down, and
        # an idle worker has nothing to lose. SIGTERM still lets a busy one close its recording.
        for process in alive:
            if process.is_alive():
                process.terminate()
