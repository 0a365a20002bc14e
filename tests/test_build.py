"""The two builds: the wheel's, with setup.py's modules compiled by mypyc, and the pure one.

The suite runs on both (``bash .ci/run``: here, then in ``scripts/compiled_tree.py``'s
copy).  In the compiled copy these tests also run the same closed loops once more with
every ``drive`` and ``emulator`` module imported from its ``.py``, and hold the two to the
bit: a semantic difference of the compiler would show there.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from drive.base.version import compiled
from scripts.compiled_tree import expected, kernels

ROOT = Path(__file__).resolve().parents[1]
LISTED = sorted(expected(ROOT))

# run in a fresh process: with FROM_SOURCE first, every drive and emulator module comes
# from its .py file, whatever lies beside it
FROM_SOURCE = """
import importlib.abc, importlib.util, sys
from pathlib import Path
class FromSource(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] not in ("drive", "emulator"):
            return None
        base = Path.cwd().joinpath(*name.split("."))
        if (base / "__init__.py").exists():
            return importlib.util.spec_from_file_location(
                name, base / "__init__.py", submodule_search_locations=[str(base)])
        if base.with_suffix(".py").exists():
            return importlib.util.spec_from_file_location(name, base.with_suffix(".py"))
        return None
sys.meta_path.insert(0, FromSource())
"""

RUNS = """
import hashlib, json, threading
from emulator.cli import add_scenario_arguments, scenario_from_args
from emulator.offline.simulate import simulate
from drive.base.version import compiled
from drive.runtime.app import run_controller
import argparse
p = argparse.ArgumentParser()
add_scenario_arguments(p)
out = {"compiled": compiled()}
for plant in ("coulomb", "lugre", "hydraulic"):
    series = simulate(scenario_from_args(p.parse_args(["--plant", plant, "--duration", "5"]))).series
    digest = hashlib.sha1()
    for name in sorted(series):
        digest.update(name.encode() + series[name].tobytes())
    out[plant] = digest.hexdigest()
bus = {"interface": "emulator", "channel": "default"}
summary = run_controller(None, {"duration_s": 2.0}, bus, threading.Event()).as_dict()
out["lockstep"] = [summary["ticks"], summary["error"], summary["theta1_hat"], summary["theta2_hat"],
                   summary["rms_tracking_error"]]
print(json.dumps(out))
"""


def run(prelude: str) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-c", prelude + RUNS], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    result: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def test_setup_compiles_the_per_sample_modules_and_they_exist() -> None:
    assert len(LISTED) > 20
    missing = [m for m in LISTED if not (ROOT / f"{m}.py").exists()]
    assert missing == []
    for core in (
        "drive/core/observer",
        "drive/core/controller",
        "drive/runtime/loop",
        "emulator/drives/node",
    ):
        assert core in LISTED


def test_the_build_is_all_or_nothing() -> None:
    """Every listed module is an extension, or none is: a copy half compiled (an older
    build's extensions left beside new ones) would call into C compiled apart."""
    kinds = {
        m: not (importlib.import_module(m.replace("/", ".")).__file__ or "").endswith(".py") for m in LISTED
    }
    # the hand-written C beside them: built with them, or absent (its Python twin runs)
    for kernel in kernels(ROOT):
        kinds[kernel] = importlib.util.find_spec(kernel.replace("/", ".")) is not None
    assert len(set(kinds.values())) == 1, kinds
    assert compiled() == next(iter(kinds.values()))


@pytest.mark.skipif(not compiled(), reason="the pure build: nothing compiled to hold to its source")
def test_the_compiled_build_computes_what_its_source_does_to_the_bit() -> None:
    native = run("")
    source = run(FROM_SOURCE)
    assert native["compiled"] is True and source["compiled"] is False
    assert native == {**source, "compiled": True}
    assert native["lockstep"][0] == 2000 and native["lockstep"][1] is None  # type: ignore[index]


def _compiled_classes() -> dict[str, set[str]]:
    """Each class of setup.py's modules, with the methods it defines."""
    import ast

    found: dict[str, set[str]] = {}
    for module in LISTED:
        for node in ast.walk(ast.parse((ROOT / f"{module}.py").read_text())):
            if isinstance(node, ast.ClassDef):
                found[node.name] = {f.name for f in node.body if isinstance(f, ast.FunctionDef)}
    return found


def test_tests_and_scripts_replace_no_method_and_subclass_only_what_allows_it() -> None:
    """In the compiled build a method set on an instance is never called, and a Python
    subclass of a compiled class is refused unless it allows one (docs/compiled-build.md):
    tests use seams instead, and only the classes that allow it are subclassed, by scripts."""
    import ast

    classes = _compiled_classes()
    methods = {m for ms in classes.values() for m in ms if not m.startswith("__")}
    allowing = {"FrictionObserver", "AdaptiveController", "MessageCodec"}
    marked = {
        node.name
        for module in LISTED
        for node in ast.walk(ast.parse((ROOT / f"{module}.py").read_text()))
        if isinstance(node, ast.ClassDef) and any("mypyc_attr" in ast.unparse(d) for d in node.decorator_list)
    }
    assert marked == allowing
    replaced, subclassed = [], []
    for p in [*(ROOT / "tests").glob("*.py"), *(ROOT / "scripts").glob("*.py")]:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Assign):
                replaced += [
                    f"{p.name}:{node.lineno} {t.attr}"
                    for t in node.targets
                    if isinstance(t, ast.Attribute)
                    and t.attr in methods
                    and not (isinstance(t.value, ast.Name) and t.value.id == "self")  # its own class's
                ]
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b).split("[")[0].split(".")[-1] for b in node.bases}
                subclassed += [f"{p.name}:{node.lineno} {b}" for b in bases & set(classes) - allowing]
                if bases & allowing:
                    assert p.parent.name == "scripts", f"{p.name}: a test subclasses {bases & allowing}"
    assert replaced == []
    assert subclassed == []


def test_the_sdist_carries_every_source_its_wheel_compiles(tmp_path: Path) -> None:
    """``python -m build`` makes the wheel from the sdist: a source the sdist lacks is a
    module the wheel cannot compile (its C replay kernel was missing, and the wheel built
    from a fresh clone's sdist came out pure)."""
    import shutil
    import tarfile

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the tracked files are not known")
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True)
    src = tmp_path / "src"
    for name in tracked.stdout.splitlines():  # a fresh clone: no egg-info, no build of before
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    made = subprocess.run(
        [sys.executable, "setup.py", "-q", "sdist", "-d", str(tmp_path / "dist")],
        cwd=src,
        capture_output=True,
        text=True,
    )
    assert made.returncode == 0, made.stderr[-2000:]
    with tarfile.open(next((tmp_path / "dist").glob("*.tar.gz"))) as sdist:
        inside = {"/".join(n.split("/")[1:]) for n in sdist.getnames()}
    needed = (
        {f"{m}.py" for m in LISTED} | {f"{k}.c" for k in kernels(ROOT)} | {f"{k}.pyi" for k in kernels(ROOT)}
    )
    assert needed - inside == set()
    assert {"pyproject.toml", "setup.py", "dbc/drive.dbc", "dbc/cia402_cst.eds"} <= inside
