"""Helpers shared by the protocol tests: edited copies of protocol files."""

from __future__ import annotations

from pathlib import Path


def edited_copy(tmp_path: Path, source: Path, old: str, new: str) -> Path:
    """A copy of ``source`` in ``tmp_path`` with ``old`` replaced by ``new`` (there once)."""
    text = source.read_text()
    assert text.count(old) == 1, old
    path = tmp_path / source.name
    path.write_text(text.replace(old, new))
    return path
