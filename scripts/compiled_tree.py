"""A copy of this tree with the wheel's compiled modules in place, to run anything on them.

    python -m scripts.compiled_tree DIR [--wheel FILE]

Copies the tree's files (tracked and untracked, not ignored) to DIR and puts beside each
listed ``.py`` the C extension that the wheel built from it (``setup.py``): Python imports
the extension ahead of the source, so the tests, the scripts and the benchmarks run in DIR
on the code a user's wheel holds.  ``--wheel``: that wheel (else it is built, which takes
about a minute).  The copy is for running, not editing: a change to a compiled module's
``.py`` in DIR does nothing until the copy is made again.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from scripts._args import parse

HERE = Path(__file__).resolve().parents[1]


def tree_files(root: Path) -> list[str]:
    out = subprocess.run(
        ["git", "-C", str(root), "ls-files", "-co", "--exclude-standard", "-z"],
        capture_output=True,
        check=True,
    ).stdout.decode()
    return [f for f in out.split("\0") if f and (root / f).is_file()]


def build_wheel(source: Path, into: Path) -> Path:
    """The wheel of ``source``, a copy with no ``build/`` of an earlier build in it (setuptools
    would put that build's extensions in the wheel too)."""
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(into), str(source)],
        check=True,
    )
    return next(into.glob("*.whl"))


def expected(root: Path) -> set[str]:
    """The modules setup.py compiles with mypyc, as module paths without their suffix."""
    return {m.removesuffix(".py") for m in re.findall(r'"([\w/]+\.py)"', (root / "setup.py").read_text())}


def kernels(root: Path) -> set[str]:
    """The C extensions setup.py builds from hand-written C, as module paths."""
    return {m.removesuffix(".c") for m in re.findall(r'"([\w/]+\.c)"', (root / "setup.py").read_text())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="where the copy goes (made anew)")
    parser.add_argument("--wheel", type=Path, help="the wheel whose extensions to use (else built)")
    args = parse(parser, argv)
    dest: Path = args.dir
    if dest.exists():
        shutil.rmtree(dest)
    for name in tree_files(HERE):
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(HERE / name, target)
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel or build_wheel(dest, Path(tmp))
        with zipfile.ZipFile(wheel) as whl:
            extensions = [n for n in whl.namelist() if n.endswith(".so")]
            modules = {n.split(".", 1)[0] for n in extensions if "/" in n}  # the shared library is at the top
            listed = expected(HERE) | kernels(HERE)
            if modules != listed:
                raise SystemExit(
                    f"compiled_tree: {wheel}: its compiled modules are not setup.py's: "
                    f"missing {sorted(listed - modules)}, not listed {sorted(modules - listed)}"
                )
            for name in extensions:
                # the DBC directory is packaged as drive.dbc; every extension is under drive/,
                # emulator/ or the top level, as in the tree
                whl.extract(name, dest)
    print(f"compiled_tree: {dest}: {len(extensions)} extensions from {Path(wheel).name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
