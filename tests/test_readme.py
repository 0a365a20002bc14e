"""The README is a map of the docs: every page it points to exists and is linked, every
Python block of it and of the pages runs, each in a fresh process, as a reader would."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from drive.base.version import compiled

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
# made by scripts from the code or a run (each says which): their lines are the data's
GENERATED = {"api.md", "benchmarks.md"}
BLOCKS = [
    (f"{page.name}:{i}", block)
    for page in PAGES
    for i, block in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), re.S))
]


def test_the_pages_have_python_examples() -> None:
    assert len(BLOCKS) >= 4


def test_the_readme_is_a_map_of_every_page() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    linked = set(re.findall(r"\]\(docs/([\w.-]+\.md)(?:#[\w-]*)?\)", text))
    assert linked == {p.name for p in PAGES[1:]}


def _prose(page: Path) -> list[tuple[int, str]]:
    """The lines of ``page`` outside code blocks and tables."""
    out, code = [], False
    for number, line in enumerate(page.read_text().splitlines(), 1):
        if line.startswith("```"):
            code = not code
        elif not code and not line.lstrip().startswith("|"):
            out.append((number, line))
    return out


def _anchor(header: str) -> str:
    return re.sub(r"[^\w\- ]", "", header.lstrip("#").strip().lower()).replace(" ", "-")


def test_prose_lines_are_short_and_links_land() -> None:
    long, broken = [], []
    for page in PAGES:
        lines = _prose(page)
        if page.name not in GENERATED:
            long += [f"{page.name}:{n}" for n, line in lines if len(line) > 120]
        for target in re.findall(r"\]\(([^)#:]*\.md)?(#[\w-]*)?\)", page.read_text()):
            path, anchor = target
            linked = (page.parent / path) if path else page
            if not linked.exists():
                broken.append(f"{page.name}: {path}")
            elif anchor and anchor[1:] not in {
                _anchor(h) for h in linked.read_text().splitlines() if h.startswith("#")
            }:
                broken.append(f"{page.name}: {path}{anchor}")
    assert long == []
    assert broken == []


@pytest.mark.parametrize("block", [b for _, b in BLOCKS], ids=[name for name, _ in BLOCKS])
def test_a_readme_python_block_runs(block: str, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", block], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()  # each example prints what it shows


@pytest.mark.skipif(compiled(), reason="made from the Python source: compiled functions carry no signature")
def test_the_api_reference_is_made_from_the_docstrings_as_they_are() -> None:
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, "-m", "scripts.api_reference", "--check"],
        capture_output=True,
        text=True,
        cwd=root,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "(undocumented)" not in (root / "docs" / "api.md").read_text()


def test_the_public_names_resolve_and_import_drive_stays_light() -> None:
    code = (
        "import sys, drive\n"
        "assert 'can' not in sys.modules and 'numpy' not in sys.modules, 'heavy imports at import drive'\n"
        "missing = [n for n in drive.__all__ if getattr(drive, n, None) is None]\n"
        "assert set(drive.__all__) - {'__version__'} == set(drive._PUBLIC)\n"
        "assert not missing, missing\n"
        "print(len(drive.__all__))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
