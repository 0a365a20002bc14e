"""The package's version, and which build of it runs: the wheel's, with the per-sample
modules compiled by mypyc (``setup.py``, docs/compiled-build.md), or the pure-Python one
(an editable install, a pure wheel).  Both programs read these here, below everything."""

from __future__ import annotations

import importlib.util

VERSION = "0.1.0"  # pyproject.toml reads it from here


def compiled() -> bool:
    """Whether the per-sample modules run as C extensions rather than Python source."""
    spec = importlib.util.find_spec("drive.core.observer")
    return spec is not None and not (spec.origin or "").endswith(".py")


def build_name() -> str:
    """``compiled`` or ``pure Python``, as ``--version`` says it."""
    return "compiled" if compiled() else "pure Python"
