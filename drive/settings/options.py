"""The command line's door to the settings: each option's bounds and choices read from the
settings class it sets, and ``--set KEY=VALUE`` for any key of the file."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Callable, Sequence
from typing import Any

from drive.settings.loader import dotted, merged
from drive.settings.schema import choices
from drive.settings.words import expected_range
from drive.settings.yamlfile import parse_yaml


def _is_int(cls: type, key: str) -> bool:
    hint = typing.get_type_hints(cls)[key]
    args = typing.get_args(hint) or (hint,)
    return int in args and float not in args


def bounded(cls: type, key: str) -> Callable[[str], float]:
    """An argparse type for ``cls``'s ``key``: a number within its ``RANGES`` (an integer
    where the field is one), refused in the settings' own words."""
    low, high = cls.RANGES[key]  # type: ignore[attr-defined]
    whole = dataclasses.is_dataclass(cls) and _is_int(cls, key)

    def parse(text: str) -> float:
        try:
            value = int(text) if whole else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if whole else 'a number'}, got {text!r}"
            ) from None
        if not low <= value <= high:  # nan is neither: refused too
            raise argparse.ArgumentTypeError(f"{expected_range(low, high)}, got {text}")
        return value

    parse.__name__ = key  # argparse names the type in an error it raises itself
    return parse


def choices_of(cls: type, key: str) -> tuple[Any, ...]:
    """The choices of ``cls``'s ``Literal`` field ``key``, for argparse's ``choices``."""
    return tuple(c for c in choices(cls)[key] if c is not None)


def assignment(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a dotted key, the value read as YAML reads it (``3``, ``1e-3``,
    ``true``, ``[-10, -98]``, ``{interface: virtual}``)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), parse_yaml(value, f"--set {key.strip()}")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_set_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--set KEY=VALUE``, repeated: any key of ``what`` (a settings file), over the file's."""
    parser.add_argument(
        "--set",
        dest="assignments",
        action="append",
        type=assignment,
        default=[],
        metavar="KEY=VALUE",
        help=f"a key of {what} over the file's, checked as the file's are; dotted for a nested key "
        "(--set controller.k1=3); repeat for several",
    )


def assignments(pairs: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    """The ``--set`` pairs as one nested mapping of overrides, in their order."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        out = merged(out, dotted(key, value))
    return out
