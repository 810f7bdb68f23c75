"""The console's viser server: viser's public share-URL tunnel is disabled for real.

viser answers a browser's ``ShareUrlRequest`` message by opening a tunnel to a public relay
(``ViserServer.request_share_url``), whatever button the page shows. A rehabilitation device
must not become reachable from outside the station by one click, so this server removes
viser's handlers for the share messages, answers each request with "no share URL", and
overrides ``request_share_url`` so no other path (the deprecated ``share=True`` argument, a
call from code) can open a tunnel either. The share button is hidden as well.

It also closes a cross-thread race in viser 1.1 (``_LoopSafeEvent``): a GUI or scene update
made from the console's own thread could leave one browser's update stream asleep for good
(observed: the e-stop banner of an open page stayed "ok").
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import threading
from typing import Any

import viser
from viser import _messages
from viser.infra import _async_message_buffer

log = logging.getLogger(__name__)


class _LoopSafeEvent(asyncio.Event):
    """An ``asyncio.Event`` that may be set from any thread.

    viser's ``AsyncMessageBuffer.push`` calls ``message_event.set()`` directly from whatever
    thread pushes an update, and again through ``call_soon_threadsafe``. ``asyncio.Event`` is
    not thread-safe: when the event loop adds a waiter while a foreign thread is inside
    ``set()``, ``set()`` raises "deque mutated during iteration" after it has already marked
    the event set but before it has woken that waiter. Every later ``set()`` then returns at
    once (the event already reads as set), the connection's sender never wakes again, and
    that browser receives nothing more. Here a ``set()`` from another thread is handed to the
    loop, where setting and waiting cannot interleave; set from the loop's own thread it acts
    at once, as before. Nothing in viser reads the event outside the loop.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._owner_loop = loop

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self._owner_loop:
            super().set()
            return
        # A closed loop has no consumer left to wake.
        with contextlib.suppress(RuntimeError):
            self._owner_loop.call_soon_threadsafe(super().set)


def _install_loop_safe_events() -> None:
    """Give every viser message buffer a ``_LoopSafeEvent`` (once per process)."""
    buffer_cls = _async_message_buffer.AsyncMessageBuffer
    if getattr(buffer_cls, "_rehab_loop_safe", False):
        return
    original_init = buffer_cls.__init__

    @functools.wraps(original_init)
    def init(self: Any, *args: Any, **kwargs: Any) -> None:
        original_init(self, *args, **kwargs)
        self.message_event = _LoopSafeEvent(self.event_loop)

    buffer_cls.__init__ = init  # type: ignore[method-assign]
    buffer_cls._rehab_loop_safe = True  # type: ignore[attr-defined]


class ConsoleServer(viser.ViserServer):
    """A ``viser.ViserServer`` that never opens a share tunnel.

    Attributes:
        share_requests_refused: how many share requests (from browsers or code) were refused.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        _install_loop_safe_events()
        kwargs.pop("share", None)
        self.share_requests_refused = 0
        self._refusal_lock = threading.Lock()
        super().__init__(*args, **kwargs)
        websock = self._websock_server
        for message_cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
            if message_cls in websock._incoming_handlers:
                websock.unregister_handler(message_cls)
        websock.register_handler(_messages.ShareUrlRequest, self._refuse_share_message)
        websock.register_handler(_messages.ShareUrlDisconnect, lambda client_id, msg: None)
        self.gui.configure_theme(show_share_button=False, show_logo=False, control_width="medium")
        # Docked, not floating over the 3D view: floating, it hid the right-hand part of the
        # view, where the camera's subject (the arm) sat.
        self.gui.main_panel.dock_right()

    def _refuse_share_message(self, client_id: int, message: object) -> None:
        log.warning("share URL requested by client %s: refused (sharing is disabled)", client_id)
        self.request_share_url()

    def request_share_url(self, verbose: bool = True) -> str | None:
        """Refuse: sharing is disabled on this console. Returns None (no URL)."""
        with self._refusal_lock:
            self.share_requests_refused += 1
        self._websock_server.queue_message(_messages.ShareUrlUpdated(None))
        return None

    def disconnect_share_url(self) -> None:
        """Nothing to disconnect: no tunnel is ever opened."""
