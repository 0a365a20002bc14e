"""Every script under scripts/ runs: its --help, and its short mode (``--quick``, seconds in
all), as users type them.  Marked ``scripts``: the suite leaves them out unless asked
(``python -m pytest -m scripts``); CI runs them on the compiled build.  A script that no
longer runs is found here, not by the next reader of the figures it made (bench_loop.py's
once failed on settings that had changed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from drive.base.version import compiled

pytestmark = pytest.mark.scripts
ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.stem for p in (ROOT / "scripts").glob("*.py") if not p.stem.startswith("_"))
# what a short mode still needs on its command line
ARGUMENTS = {
    "bench_trees": ["."],  # the other checkout: this one, against itself
    "reproduce_paper": ["{tmp}"],  # where the figures go
}
# run by CI itself (.ci/run), at full length: a short mode would add nothing
CI_RUNS = {
    "compiled_tree": "builds the compiled tree the second suite runs on",
    "vcan_guest": "boots the qemu guest the SocketCAN tests run in",
    # real-time runs with a node client: seconds of both cores, which beside a suite made
    # its real-time tests miss their drives' watchdogs
    "bench_live": "runs its short mode alone, after the suites",
}


def run(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", f"scripts.{name}", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def test_every_script_is_listed() -> None:
    assert len(SCRIPTS) > 20 and set(ARGUMENTS) | set(CI_RUNS) <= set(SCRIPTS)


@pytest.mark.parametrize("name", SCRIPTS)
def test_a_script_says_how_to_run_it(name: str) -> None:
    said = run(name, "--help")
    assert said.returncode == 0, said.stderr
    assert said.stdout.startswith("usage:") and "--quick" in said.stdout, said.stdout


@pytest.mark.parametrize("name", [s for s in SCRIPTS if s not in CI_RUNS])
def test_a_script_runs_in_its_short_mode(name: str, tmp_path: Path) -> None:
    if name == "api_reference" and compiled():
        pytest.skip("made from the Python source: compiled functions carry no signature")
    said = run(name, "--quick", *(a.format(tmp=tmp_path) for a in ARGUMENTS.get(name, [])))
    assert said.returncode == 0, (
        f"{name} --quick exited {said.returncode}:\n{said.stdout[-2000:]}\n{said.stderr[-3000:]}"
    )
    assert said.stdout.strip(), "printed nothing"
