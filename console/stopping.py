"""Stop requests from signals for the command-line loops (``rehab serve``, the bus tools).

A Python signal handler runs in the main thread between two bytecodes, possibly while that
thread holds a lock. ``threading.Event.set`` takes the event's own lock, so an ``Event.set`` in
a handler deadlocks when the signal lands while the main thread is inside ``Event.wait`` on the
same event and holds it (between ``with self._cond`` and the lock's release in
``Condition.wait``): ``rehab serve`` hung so in 6 of 26 SIGTERM shutdowns run under pytest,
with the loop still running and the port taken. The handler here only assigns an attribute, which
takes no lock; ``wait`` polls it.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable
from types import FrameType
from typing import Any, TypeVar

T = TypeVar("T")

POLL_S = 0.05
"""How often ``StopRequest.wait`` looks at the flag [s]: the delay a stop request may wait."""


class StopRequest:
    """A flag that the given signals set, for ``with StopRequest(...) as stop:`` loops.

    Inside the block, each of ``signals`` sets the flag instead of its previous action
    (installed only in the main thread, the only one Python delivers signals to); the previous
    handlers come back on exit.
    """

    def __init__(self, signals: Iterable[signal.Signals] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signals = tuple(signals)
        self._requested = False
        self._previous: dict[signal.Signals, Any] = {}

    def _handle(self, _signum: int, _frame: FrameType | None) -> None:
        self._requested = True

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in self.signals:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *_exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def set(self) -> None:
        """Request the stop (as a signal would)."""
        self._requested = True

    def clear(self) -> None:
        """Withdraw the request (a loop that handles one and goes on)."""
        self._requested = False

    def is_set(self) -> bool:
        return self._requested

    def wait(self, timeout_s: float) -> bool:
        """Sleep until the stop is requested or ``timeout_s`` [s] has passed; return the flag."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._requested:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(POLL_S, remaining))
        return self._requested


def unless_interrupted(load: Callable[[], T]) -> T | None:
    """``load()`` with SIGINT only noted while it runs; None if a SIGINT came meanwhile.

    For a command's imports (a second or so): a KeyboardInterrupt raised inside an import can
    surface as another error (Python wraps it in a RuntimeError in a class's ``__set_name__``),
    and a process started with SIGINT ignored (a script's background job) would ignore it.
    Nothing has started then, so the caller just says ``interrupted`` and ends.
    """
    with StopRequest((signal.SIGINT,)) as request:
        try:
            value = load()
        except KeyboardInterrupt:
            return None
    return None if request.is_set() else value
