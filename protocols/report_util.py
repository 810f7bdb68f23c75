"""Small helpers shared by the protocol reports: markdown tables and headless matplotlib figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """Lines of a GitHub-flavoured markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return out


def figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Any, list[Any]]:
    """A figure and its axes as a flat list."""
    fig, axes = plt.subplots(rows, cols, figsize=size, squeeze=False)
    return fig, [ax for row in axes for ax in row]


def save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def safety_trips_section(results: Sequence[Any], how_scored: str) -> list[str]:
    """Report lines listing every condition a safety trip cut short, or none if none tripped.

    Args:
        results: condition results with ``condition.id`` and ``metrics["safety_trip"]``.
        how_scored: one sentence on how the report scores a tripped condition.
    """
    trips = [(r.condition.id, r.metrics.get("safety_trip")) for r in results]
    rows = [[cid, reason] for cid, reason in trips if reason]
    if not rows:
        return []
    return [
        "## Safety trips",
        "",
        *markdown_table(["condition", "reason"], rows),
        "",
        how_scored,
        "",
    ]


def report_header(protocol: Any, results: Sequence[Any]) -> list[str]:
    """A report's opening lines: name, description, the settings it ran with, what it covers.

    A reader comparing a report with the paper must see what the protocol changed from the
    device's defaults, and whether a run with ``--only`` left conditions out (its checks then
    compare only what ran).

    Args:
        protocol: the parsed protocol (``name``, ``description``, ``settings``,
            ``conditions``).
        results: the condition results of this run (``condition.id``).
    """
    lines = [f"# {protocol.name}", "", protocol.description, ""]
    settings = {k: v for k, v in protocol.settings.items() if k != "note"}
    if settings:
        listed = ", ".join(f"`{k} = {v!r}`" for k, v in settings.items())
        lines += [f"Settings: {listed}; every other parameter at the device's default.", ""]
    ran = {r.condition.id for r in results}
    left_out = [c.id for c in protocol.conditions if c.id not in ran]
    if left_out:
        lines += [
            f"**A part of the protocol**: {len(ran)} of its {len(protocol.conditions)} "
            f"conditions ran (`--only`); left out: {', '.join(left_out)}. Medians and checks "
            "below are over what ran.",
            "",
        ]
    return lines
