"""The type checker, linter and formatter pass on the whole repository.

Run as tests so that a type error, a lint finding or an unformatted file fails the suite. Each
tool reads its configuration from pyproject.toml; a tool that is not installed skips.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, (
        f"{' '.join(args)} exited with {done.returncode}:\n{done.stdout}{done.stderr}"
    )


def test_mypy() -> None:
    pytest.importorskip("mypy")
    _run("mypy")


def test_ruff_check() -> None:
    pytest.importorskip("ruff")
    _run("ruff", "check", ".")


def test_ruff_format() -> None:
    pytest.importorskip("ruff")
    _run("ruff", "format", "--check", ".")
