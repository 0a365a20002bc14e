"""Which build of the package runs: the wheel's, with the per-sample modules compiled by
mypyc (``setup.py``), or the pure-Python one (an editable install, a pure wheel)."""

from __future__ import annotations


def compiled() -> bool:
    """Whether the per-sample modules run as C extensions rather than Python source."""
    from drive.core import observer

    return not (observer.__file__ or "").endswith(".py")


def build_name() -> str:
    return "compiled" if compiled() else "pure Python"
