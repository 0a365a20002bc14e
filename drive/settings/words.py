"""How a settings error quotes a value and says what a field expects: one wording for the
file, for Python and for the command line."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, get_args, get_origin


def excerpt_text(text: str, limit: int = 60) -> str:
    """``text`` cut to ``limit`` characters."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def excerpt(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    return excerpt_text(repr(value), limit)


def expected_range(low: float, high: float) -> str:
    return f"expected a number from {low:g} to {high:g}"


def describe(tp: Any) -> str:
    """What a value of type ``tp`` is, as an error says it expected one."""
    origin = get_origin(tp)
    if origin is typing.Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp) or origin is dict:
        return "a mapping"
    if origin in (list, tuple):
        return "a list"
    return getattr(tp, "__name__", str(tp))
