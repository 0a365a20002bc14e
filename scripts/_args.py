"""The one flag every script shares: ``--quick``, its short mode of seconds.

A script's short mode runs every step it has, over runs short enough that the whole of it
takes seconds: ``tests/test_scripts.py`` runs each so, so that a script that no longer
runs is found by CI, not by the next reader of a figure it made.  Its figures are not the
docs' (those come from the full runs each page names).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any


def parse(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None = None, **short: Any
) -> argparse.Namespace:
    """``parser``'s arguments with ``--quick`` added: where given, each of ``short`` (an
    argument's name and its short value) replaces what the arguments said."""
    shown = ", ".join(f"--{name.replace('_', '-')} {value}" for name, value in short.items())
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"the short mode, seconds in all ({shown or 'as it is'}): a smoke test, not figures",
    )
    args = parser.parse_args(argv)
    if args.quick:
        for name, value in short.items():
            setattr(args, name, value)
    return args
