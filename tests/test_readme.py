"""Every Python block of the README runs, each in a fresh process, as a reader would."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from drive.base.version import compiled

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_the_readme_has_python_examples() -> None:
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_a_readme_python_block_runs(block: str, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", block], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()  # each example prints what it shows


@pytest.mark.skipif(compiled(), reason="made from the Python source: compiled functions carry no signature")
def test_the_api_reference_is_made_from_the_docstrings_as_they_are() -> None:
    script = Path(__file__).resolve().parents[1] / "scripts" / "api_reference.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert "(undocumented)" not in (script.parents[1] / "docs" / "api.md").read_text()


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
