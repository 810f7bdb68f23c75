"""The console's viser server: viser's public share-URL tunnel is disabled for real.

viser answers a browser's ``ShareUrlRequest`` message by opening a tunnel to a public relay
(``ViserServer.request_share_url``), whatever button the page shows. A rehabilitation device
must not become reachable from outside the station by one click, so this server removes
viser's handlers for the share messages, answers each request with "no share URL", and
overrides ``request_share_url`` so no other path (the deprecated ``share=True`` argument, a
call from code) can open a tunnel either. The share button is hidden as well.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import viser
from viser import _messages

log = logging.getLogger(__name__)


class ConsoleServer(viser.ViserServer):
    """A ``viser.ViserServer`` that never opens a share tunnel.

    Attributes:
        share_requests_refused: how many share requests (from browsers or code) were refused.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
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
