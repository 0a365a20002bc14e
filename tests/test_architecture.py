"""The layering of the design notes, checked on the source: who may import whom."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IO_MODULES = {"can", "cantools", "time", "socket", "os", "pathlib", "yaml", "threading", "subprocess", "io"}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


def test_drive_never_imports_emulator() -> None:
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "drive").rglob("*.py") if "emulator" in imports(p)]
    assert offenders == []


def test_numerical_core_and_plants_do_no_io() -> None:
    pure = [*(ROOT / "drive" / "core").glob("*.py"), *(ROOT / "emulator" / "plants").glob("*.py")]
    assert len(pure) > 10
    offenders = {
        str(p.relative_to(ROOT)): sorted(imports(p) & IO_MODULES) for p in pure if imports(p) & IO_MODULES
    }
    assert offenders == {}


def test_the_protocol_layer_takes_units_from_the_core_not_the_controller() -> None:
    allowed = {"drive.core.units", "drive.core.encoder", "drive.core.timeline"}
    offenders = {}
    for p in (ROOT / "drive" / "protocol").glob("*.py"):
        tree = ast.parse(p.read_text())
        core = {
            n.module
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("drive.core")
        }
        if core - allowed:
            offenders[p.name] = sorted(core - allowed)
    assert offenders == {}
