"""Where a field of a TOML file is: the line a message about it should name.

``tomllib`` returns plain dicts and lists without positions, so a checker that finds a bad value
has only its key path, e.g. ``("participants", 1, "mass_kg")``. :func:`line_of` finds that path
in the file's text: the key's own line, or, when the key is not there (a missing key), the
header of the nearest table on the path that is, so a message points at the table to edit.

The finder reads headers (``[table]``, ``[[array.of.tables]]``) and ``key = value`` lines, the
forms the project's data files use; it does not parse TOML (the file has been parsed already).
Quoted and dotted keys are not looked up; such a field is reported at its table.

Errors found before there is a key path have a place too: :func:`syntax_error_at` gives the
line of a ``tomllib`` syntax error, :func:`undecodable_at` the line and column of a byte that is
not UTF-8, so that every message about a file can start ``FILE:LINE:``.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass

KeyPath = Sequence[str | int]
"""A field's path from the root: table and key names, and 0-based indices into arrays."""

_HEADER = re.compile(
    r"^\s*(\[\[?)\s*([A-Za-z0-9_-]+(?:\s*\.\s*[A-Za-z0-9_-]+)*)\s*\]\]?\s*(?:#.*)?$"
)


@dataclass(frozen=True)
class _Table:
    """Where one table's text is: its header line (None at the root) and its lines."""

    name: str | None  # dotted name; None inside an inline table (no headers below it)
    header: int | None  # 0-based line of its header
    own: range  # lines holding its own keys
    region: range  # its lines with those of its sub-tables


def _headers(lines: list[str]) -> list[tuple[int, str]]:
    """(0-based line, dotted name) of every ``[table]`` and ``[[table]]`` header."""
    out = []
    for n, line in enumerate(lines):
        match = _HEADER.match(line)
        if match:
            out.append((n, re.sub(r"\s+", "", match.group(2))))
    return out


def _key_line(lines: list[str], rows: range, key: str, inline: bool) -> int | None:
    """First line in ``rows`` assigning ``key`` (in an inline table when ``inline``)."""
    pattern = (
        re.compile(rf"[{{,]\s*{re.escape(key)}\s*=")
        if inline
        else re.compile(rf"^\s*{re.escape(key)}\s*=")
    )
    return next((n for n in rows if pattern.search(lines[n])), None)


def _sub_table(
    headers: list[tuple[int, str]], parent: _Table, part: str, index: int | None, end: int
) -> _Table | None:
    """The table ``part`` (the ``index``-th of an array of tables) inside ``parent``."""
    full = f"{parent.name}.{part}" if parent.name else part
    hits = [n for n, name in headers if name == full and n in parent.region]
    n = index or 0
    if len(hits) <= n:
        return None
    start = hits[n]
    later = [m for m, name in headers if m > start]
    own_end = later[0] if later else end
    outside = [m for m, name in headers if m > start and not name.startswith(full + ".")]
    region_end = min(outside[0] if outside else end, parent.region.stop)
    return _Table(full, start, range(start + 1, own_end), range(start, region_end))


def _index(part: str | int | None) -> int | None:
    return part if isinstance(part, int) else None


def line_of(text: str, path: KeyPath) -> int | None:
    """Line (1-based) of a field in the TOML ``text``, or of the nearest table that holds it.

    Args:
        text: the file's text, as read.
        path: the field's key path, e.g. ``("complexity", 1, "state", 2, "hold_s")`` for
            ``hold_s`` of the third ``[[complexity.state]]`` of the second ``[[complexity]]``.

    Returns:
        The key's line; when the key is not found, the header line of the deepest table on the
        path that is (for a missing key, the table that lacks it); None when not even the first
        part is found (a key missing from the root table, which has no header).

    A key is looked up only among its own table's lines, so a key missing from one
    ``[[participants]]`` entry is reported at that entry's header, never at another entry's key.
    """
    lines = text.splitlines()
    headers = _headers(lines)
    first = headers[0][0] if headers else len(lines)
    table = _Table("", None, range(first), range(len(lines)))
    found: int | None = None
    for i, part in enumerate(path):
        if isinstance(part, int):
            continue
        nxt = path[i + 1] if i + 1 < len(path) else None
        inline = table.name is None
        line = _key_line(lines, table.own, part, inline)
        if line is not None:
            found = line
            table = _Table(None, line, range(line, line + 1), range(line, line + 1))
            continue
        sub = None if inline else _sub_table(headers, table, part, _index(nxt), len(lines))
        if sub is None:
            break
        found, table = sub.header, sub
    return None if found is None else found + 1


_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")
"""Where tomllib (Python 3.11) puts a syntax error's position: at the end of its message only."""
_TOML_AT_END = re.compile(r"\s*\(at end of document\)$")
_TOML_HINTS = {
    "Cannot overwrite a value": "a key (or the first part of a dotted key) given a value twice",
}
"""What tomllib's terser messages mean, added after them."""


def syntax_error_at(err: tomllib.TOMLDecodeError, text: str) -> tuple[int | None, str]:
    """The line (1-based) of a TOML syntax error and its message without the line.

    tomllib ends its message with "(at line L, column C)"; the line is taken out (a caller puts
    it first, ``FILE:L:``, where editors look for it) and the column kept: ``Invalid value
    (column 8)``. "(at end of document)" is the last line, and the message says so; a duplicated
    key's terse "Cannot overwrite a value" says what it means. The line is None only for a
    message of another form (kept whole).
    """
    message = str(err)
    match = _TOML_POSITION.search(message)
    if match:
        line: int | None = int(match.group(1))
        what, where = message[: match.start()], f" (column {match.group(2)})"
    elif match := _TOML_AT_END.search(message):
        line = max(1, len(text.splitlines()))
        what, where = message[: match.start()], " (at end of file)"
    else:
        return None, message
    hint = _TOML_HINTS.get(what)
    return line, what + where + (f": {hint}" if hint else "")


def undecodable_at(data: bytes, err: UnicodeDecodeError) -> tuple[int, int]:
    """The line and column (1-based, in characters) of the first byte ``err`` could not decode.

    ``err.start`` is a byte offset into ``data``; the column counts the characters before it on
    its line (any earlier bad byte of that line as one character).
    """
    before = data[: err.start]
    line_start = before.rfind(b"\n") + 1
    column = len(before[line_start:].decode("utf-8", errors="replace")) + 1
    return before.count(b"\n") + 1, column
