"""Who may command the device: one operator, every other browser an observer.

Rules:
- the first browser to connect becomes the operator; later ones observe;
- an observer may take control at any time (the operator becomes an observer);
- when the operator's browser goes away, the longest-connected observer becomes the
  operator, so a running session is never left without one; with nobody left, the next
  browser to connect becomes the operator;
- the emergency stop is not arbitrated: every browser may press it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

RoleListener = Callable[[int | None, int | None], None]
"""Called with (previous operator, new operator) after every change."""


class ControlArbiter:
    """Operator/observer roles of connected clients (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients: list[int] = []
        self._operator: int | None = None
        self._listeners: list[RoleListener] = []

    @property
    def operator(self) -> int | None:
        return self._operator

    def clients(self) -> tuple[int, ...]:
        with self._lock:
            return tuple(self._clients)

    def add_listener(self, listener: RoleListener) -> None:
        self._listeners.append(listener)

    def is_operator(self, client_id: int) -> bool:
        return self._operator == client_id

    def connect(self, client_id: int) -> bool:
        """Register a client; True if it became the operator."""
        with self._lock:
            if client_id not in self._clients:
                self._clients.append(client_id)
            previous = self._operator
            if previous is None:
                self._operator = client_id
        if previous is None:
            self._notify(None, client_id)
            return True
        return False

    def disconnect(self, client_id: int) -> None:
        """Forget a client; hand the operator role on if it held it."""
        with self._lock:
            if client_id in self._clients:
                self._clients.remove(client_id)
            if self._operator != client_id:
                return
            self._operator = self._clients[0] if self._clients else None
            new = self._operator
        self._notify(client_id, new)

    def take_control(self, client_id: int) -> int | None:
        """Make ``client_id`` the operator; returns the previous one (None if none)."""
        with self._lock:
            if client_id not in self._clients:
                raise ValueError(f"client {client_id} is not connected")
            previous = self._operator
            self._operator = client_id
        if previous != client_id:
            self._notify(previous, client_id)
        return previous

    def _notify(self, previous: int | None, new: int | None) -> None:
        for listener in list(self._listeners):
            listener(previous, new)
