"""The API reference, made from the docstrings of ``drive``'s public names.

python -m scripts.api_reference          # writes docs/api.md
python -m scripts.api_reference --check  # exit 1 if docs/api.md is not what it makes
"""

from __future__ import annotations

import argparse
import inspect
import sys
from pathlib import Path

import drive
from scripts._args import parse

OUT = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _doc(obj: object) -> str:
    return inspect.cleandoc(obj.__doc__ or "(undocumented)")


def _signature(obj: object) -> str:
    try:
        return str(inspect.signature(obj))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return ""


def _members(cls: type) -> list[str]:
    """The public methods and properties a class defines itself, in source order."""
    out = []
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            out.append(f"#### `{cls.__name__}.{name}` (property)\n\n{_doc(member)}\n")
        elif inspect.isfunction(member) or isinstance(member, classmethod | staticmethod):
            func = member.__func__ if isinstance(member, classmethod | staticmethod) else member
            out.append(f"#### `{cls.__name__}.{name}{_signature(func)}`\n\n{_doc(func)}\n")
    return out


def reference() -> str:
    parts = [
        "# API reference\n",
        "Made by `python -m scripts.api_reference` from the docstrings of the names `drive` "
        "exports (`drive/__init__.py`); do not edit by hand.\n",
        _doc(drive) + "\n",
    ]
    for name in drive.__all__:
        if name == "__version__":
            continue
        obj = getattr(drive, name)
        where = f"`{obj.__module__}`"
        if inspect.isclass(obj):
            parts.append(f"## `{name}{_signature(obj)}`\n\nclass, from {where}\n\n{_doc(obj)}\n")
            parts.extend(_members(obj))
        else:
            parts.append(f"## `{name}{_signature(obj)}`\n\nfunction, from {where}\n\n{_doc(obj)}\n")
    return "\n".join(parts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="compare with docs/api.md, write nothing")
    args = parse(parser, None, check=True)
    text = reference()
    if args.check:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT}: out of date; run python -m scripts.api_reference", file=sys.stderr)
            return 1
        print(f"{OUT}: up to date")
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
