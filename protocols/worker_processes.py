"""The lifetime of a run's processes and its signals: a run stops the same way however it is
signalled, and its helpers end with it, however it ends.

:func:`run_signals` sets up the run's main process: SIGINT raises KeyboardInterrupt there even
when the process started with SIGINT ignored (a background job of a non-interactive shell
does), and the signal that interrupted the run is noted (:func:`interrupt_signal`).

A process pool's workers wait for work on a queue whose writing end they hold themselves, so
a run's main process that dies (SIGTERM, SIGKILL, the OOM killer) left them waiting for ever.
:func:`init_worker` is the workers' initializer: on Linux the kernel sends them SIGTERM when
the process that started them ends. SIGINT and SIGTERM interrupt the condition a worker runs
(:func:`busy`), so its recording closes; SIGTERM then ends the worker. :func:`interrupt` stops
the conditions still running when a signal interrupted the run's main process only: it sends
their workers the signal the main process got, as a terminal's Ctrl-C or a signal to the whole
process group would have, so they close their recordings, and terminates them if they have not
ended after a grace period.

A condition run in the main process itself has no such second chance: a SIGKILL of that
process leaves its recording without summary or footer. :func:`guarded_parts` starts a
guardian process for those runs, which finishes such a recording once the run has ended
(``protocols.recording.guard_parts``).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Collection, Iterable, Iterator
from concurrent.futures import Future
from concurrent.futures import wait as wait_for
from multiprocessing.process import BaseProcess
from pathlib import Path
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
GUARD_WAIT_S = 60.0
"""How long the end of a run waits for its guardian [s]: it normally ends at once (no part left
unclosed); finishing a cut part copies about 100 000 messages a second (a 20-minute condition's
240 000 states in a few seconds)."""
_GUARD_CODE = "import sys; from protocols.recording import guard_parts; guard_parts(sys.argv[1])"
_PROJECT_ROOT = Path(__file__).resolve().parents[1]


_busy = False
"""Whether this worker runs a condition now (set by :func:`busy`)."""
_ending = False
"""Whether a SIGTERM asked this worker to end once its condition has closed."""
_signalled: signal.Signals | None = None
"""The signal that last interrupted this process's condition or run (noted where handled)."""


def interrupt_signal() -> signal.Signals:
    """The signal that interrupted the condition or run in this process: SIGTERM when one was
    noted, else SIGINT (Ctrl-C, ``kill -INT``, or a KeyboardInterrupt raised by code)."""
    return _signalled if _signalled is not None else signal.SIGINT


@contextlib.contextmanager
def run_signals() -> Iterator[None]:
    """Set up the run's main process for the block: SIGINT raises KeyboardInterrupt
    (``signal.default_int_handler``), and a SIGTERM handler in place (``rehab run``'s) is
    wrapped to note the signal for :func:`interrupt_signal`. Both are put back afterwards.

    A process started with SIGINT ignored (a background job ``cmd &`` of a shell script)
    keeps it ignored, and Python then installs no KeyboardInterrupt handler: ``kill -INT``
    would not stop the run. Outside the main thread, where signals cannot be set, nothing is.
    """
    global _signalled
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _signalled = None
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    previous_term = signal.getsignal(signal.SIGTERM)
    noting = _noting(signal.SIGTERM, previous_term) if callable(previous_term) else None
    if noting is not None:
        signal.signal(signal.SIGTERM, noting)
    try:
        yield
    finally:
        # Put back only what is still this block's: a handler may have replaced itself (a
        # first SIGTERM makes a second one end the process at once).
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)
        if noting is not None and signal.getsignal(signal.SIGTERM) is noting:
            signal.signal(signal.SIGTERM, previous_term)


def _noting(
    sig: signal.Signals, handler: Callable[[int, FrameType | None], Any]
) -> Callable[[int, FrameType | None], Any]:
    """``handler``, noting ``sig`` for :func:`interrupt_signal` before it runs."""

    def note_then_handle(signum: int, frame: FrameType | None) -> Any:
        global _signalled
        _signalled = sig
        return handler(signum, frame)

    return note_then_handle


@contextlib.contextmanager
def stops_ignored() -> Iterator[None]:
    """SIGINT and SIGTERM ignored for the block, in the main process's main thread (elsewhere
    no Python handler runs): for the few milliseconds in which a finished run's outputs are
    moved into place, where a stop would leave half of them moved."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
    global _signalled
    if _busy:
        _signalled = signal.SIGINT
        raise KeyboardInterrupt


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    global _ending, _signalled
    if not _busy:
        os._exit(EXIT_TERMINATED)
    if not _ending:  # a second SIGTERM must not cut the recording's close short
        _ending = True
        _signalled = signal.SIGTERM
        raise KeyboardInterrupt


@contextlib.contextmanager
def busy() -> Iterator[None]:
    """Mark this worker as running a condition, which SIGINT and SIGTERM then interrupt; after
    a SIGTERM the worker ends when the condition has closed."""
    global _busy, _signalled
    _busy, _signalled = True, None
    try:
        yield
    finally:
        _busy = False
        if _ending:
            os._exit(EXIT_TERMINATED)


def workers_since(before: Collection[BaseProcess]) -> list[BaseProcess]:
    """This process's children started since ``before`` was taken (``active_children()``)."""
    return [p for p in multiprocessing.active_children() if p not in before]


def interrupt(
    running: Iterable[Future[Any]],
    workers: Iterable[BaseProcess],
    sig: signal.Signals = signal.SIGINT,
) -> None:
    """Stop the conditions still running after an interruption of the run.

    Waits ``SETTLE_S`` for them to end by themselves, then sends ``sig`` to the workers still
    alive, waits ``GRACE_S`` more, and terminates those left.

    Args:
        running: the futures of the conditions handed to the pool and not yet done.
        workers: the pool's worker processes.
        sig: the signal that interrupted the run (SIGINT or SIGTERM), passed on so that each
            recording says what stopped it; a worker SIGTERM stopped ends after closing it.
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
            os.kill(process.pid, sig)  # type: ignore[arg-type]
    if wait_for(pending, timeout=GRACE_S).not_done:
        # The pool does not say which worker runs which condition; it is shutting down, and
        # an idle worker has nothing to lose. SIGTERM still lets a busy one close its recording.
        for process in alive:
            if process.is_alive():
                process.terminate()


@contextlib.contextmanager
def guarded_parts(parts_dir: Path) -> Iterator[None]:
    """Run the block (conditions recorded in this process into ``parts_dir``) with a guardian
    process that finishes any part left unclosed when the block or this process ends, however
    it ends.

    The guardian waits for the end of its standard input, whose writing end this process alone
    holds: the kernel closes it when this process dies, SIGKILL included. It runs in a session
    of its own, so that Ctrl-C or a signal to the run's process group leaves it to its job, and
    it ends by itself once that is done. Without it, a SIGKILL of this process left the part
    being written without summary or footer, which ``mcap.reader.make_reader`` cannot open.
    """
    guard = subprocess.Popen(
        [sys.executable, "-c", _GUARD_CODE, str(parts_dir)],
        stdin=subprocess.PIPE,
        env=_env_with_project(),
        start_new_session=True,
    )
    try:
        yield
    finally:
        if guard.stdin is not None:  # always (stdin=PIPE); the check is for the type
            guard.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):  # it ends by itself then
            guard.wait(timeout=GUARD_WAIT_S)


def _env_with_project() -> dict[str, str]:
    """This environment, with the project importable for a child run from anywhere."""
    env = dict(os.environ)
    paths = [str(_PROJECT_ROOT), *filter(None, [env.get("PYTHONPATH")])]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env
