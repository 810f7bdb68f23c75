"""JSON Schemas (draft 2020-12) of the bus payloads: state, event, status, command reply."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

NAMES = ("state", "event", "status", "command_reply")


@cache
def _text(name: str) -> str:
    if name not in NAMES:
        raise ValueError(f"schema must be one of {list(NAMES)}, got {name!r}")
    return resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")


def schema_text(name: str) -> str:
    """The schema file's text, e.g. to embed in a recording."""
    return _text(name)


def load_schema(name: str) -> dict[str, Any]:
    """A fresh copy of the named schema (one of NAMES)."""
    return json.loads(_text(name))
