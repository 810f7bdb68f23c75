"""Debian's Chromium, headless, as the browser tests and the console benchmark drive it.

Playwright launches the system browser (the ``chromium`` package), never one of its own
downloads. The flags keep a headless run quiet and reproducible: no GPU (software WebGL), no
sandbox (root in a container), and none of the background traffic a first run starts.
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
"""Where Debian's ``chromium`` package installs the browser."""

CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
)
