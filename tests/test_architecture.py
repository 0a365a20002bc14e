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
    for p in (ROOT / "drive" / "protocol").rglob("*.py"):
        tree = ast.parse(p.read_text())
        core = {
            n.module
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("drive.core")
        }
        if core - allowed:
            offenders[p.name] = sorted(core - allowed)
    assert offenders == {}


def test_the_runtime_reads_the_clock_through_its_time_source_alone() -> None:
    """Port, loop, clocks, sequencer and traffic log take a TimeSource: a test runs them
    in simulated time (tests/test_simulated_time.py), and none reads the host's clock."""
    runtime = sorted([*(ROOT / "drive" / "runtime").glob("*.py"), *(ROOT / "drive" / "base").glob("*.py")])
    offenders = [p.name for p in runtime if "time" in imports(p) and p.name != "timesource.py"]
    assert offenders == []
    emulated = ROOT / "emulator" / "drives" / "node.py"
    assert "time" not in imports(emulated)  # the emulated drive's schedule too


def _drive_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("drive"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("drive")}
    return found


FLOOR = (
    "drive.core",
    "drive.protocol",
    "drive.base",
    "drive.errors",
    "drive.settings",
    "drive.files",
    "drive.plotting",
)


def test_the_emulator_stands_on_the_core_the_protocols_and_the_ground_floor_alone() -> None:
    """A separate program: it shares the core, the protocol layer and the ground floor
    (bus, clock, real-time set-up, command-line helpers) with the controller, and nothing of
    the controller itself (its runtime, its command line, its tuning); of ``drive`` itself
    it reads the version, which the package's lazy ``__init__`` holds alone."""
    offenders = {
        str(p.relative_to(ROOT)): sorted(
            m for m in _drive_modules(p) if m != "drive" and not m.startswith(FLOOR)
        )
        for p in (ROOT / "emulator").rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_ground_floor_imports_the_errors_alone() -> None:
    """drive/base (bus, clock, real-time set-up, command-line helpers, the version) stands
    under everything, settings included: of the project it imports drive.errors alone
    (and its own modules)."""
    below = {
        str(p.relative_to(ROOT)): {
            m for m in _drive_modules(p) if m != "drive.errors" and not m.startswith("drive.base.")
        }
        for p in (ROOT / "drive" / "base").glob("*.py")
    }
    assert {k: sorted(v) for k, v in below.items() if v} == {}


def test_the_settings_stand_just_above_the_protocol_layer() -> None:
    """Settings build the core's configuration and the protocol's profiles, and nothing
    above them: the runtime, tuning, the command lines and the emulator import them."""
    allowed = ("drive.core", "drive.protocol", "drive.errors", "drive.files", "drive.settings")
    offenders = {
        p.name: sorted(m for m in _drive_modules(p) if not m.startswith(allowed))
        for p in (ROOT / "drive" / "settings").glob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}
    dataclass_modules = [
        str(p.relative_to(ROOT))
        for top in ("drive", "emulator")
        for p in (ROOT / top).rglob("*.py")
        if "RANGES" in p.read_text() and "settings" not in p.parts
    ]
    assert dataclass_modules == []  # every range table is on this floor


def test_one_settings_contract_for_what_both_programs_share() -> None:
    """The drive's side of the settings (profile, DBC, rate, encoder, command freshness) is
    one dataclass both settings extend, with one range table, checked the same way from a
    file and from Python."""
    import dataclasses

    import pytest

    from drive.errors import ConfigError
    from drive.settings.controller import DriveSettings, load_settings
    from drive.settings.emulator import EmulatorSettings
    from drive.settings.shared import SharedDriveSettings

    shared = {f.name for f in dataclasses.fields(SharedDriveSettings)}
    for cls in (DriveSettings, EmulatorSettings):
        assert issubclass(cls, SharedDriveSettings)
        assert {k: cls.RANGES[k] for k in SharedDriveSettings.RANGES} == SharedDriveSettings.RANGES
        own = {f.name for f in dataclasses.fields(cls)} - shared
        assert not own & shared
    with pytest.raises(
        ConfigError, match=r"^feedback_timeout_ticks: expected a number from 1 to 5000, got 20000$"
    ):
        DriveSettings(feedback_timeout_ticks=20000)  # before, Python took up to 30000
    with pytest.raises(
        ConfigError, match=r"^the command line: feedback_timeout_ticks: expected a number from 1 to 5000"
    ):
        load_settings(None, {"feedback_timeout_ticks": 20000})
    with pytest.raises(ConfigError, match=r"^rate_hz: expected a number from 1 to 20000, got 0$"):
        EmulatorSettings(rate_hz=0)


def test_every_package_is_in_the_wheel() -> None:
    """A package left out of pyproject's list is missing from the wheel alone (the
    editable install finds it): CI's wheel check once failed so on drive.base."""
    import pytest

    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("drive", "emulator")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found <= listed, sorted(found - listed)


def test_the_control_loop_runs_without_numpy() -> None:
    # the controller's process (its loop, the emulator bus in lockstep) keeps its memory
    # small: numpy (12 MiB resident) is for simulations, tuning and plots, imported there
    import subprocess
    import sys

    code = (
        "import sys, can, drive.runtime.app, emulator.bus.canbus\n"
        "print(drive.runtime.app.run_controller(None, {'duration_s': 0.05}, {'interface': 'emulator'},"
        " __import__('threading').Event()).ticks, 'numpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["50", "False"], out.stdout + out.stderr


def test_a_run_is_assembled_in_one_place() -> None:
    """``drive run`` (and the demo through it) and the Python API's Loop go through one
    :class:`~drive.runtime.run.Run`: the drives are enabled, ticked and stopped there alone."""
    makers = ("start_drives(", "stop_drives(", "make_clock(", "Recorder(", "ControlLoop(")
    found = {
        str(p.relative_to(ROOT)): [m for m in makers if m in p.read_text()]
        for p in (ROOT / "drive").rglob("*.py")
        if p.name not in ("run.py", "clocks.py", "record.py")
    }
    assert {k: v for k, v in found.items() if v} == {}
    for path in ("drive/runtime/app.py", "drive/api.py"):
        assert "Run(" in (ROOT / path).read_text(), path


def test_no_function_is_longer_than_a_screen() -> None:
    """80 lines at most in drive/ and emulator/: a longer one holds several steps that want
    names of their own."""
    long = {}
    for p in [*(ROOT / "drive").rglob("*.py"), *(ROOT / "emulator").rglob("*.py")]:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno is not None:
                lines = node.end_lineno - node.lineno + 1
                if lines > 80:
                    long[f"{p.relative_to(ROOT)}:{node.lineno} {node.name}"] = lines
    assert long == {}


def test_the_top_level_holds_only_what_the_readme_s_layout_names() -> None:
    """Every file and folder that git keeps at the top is a row of the README's layout table:
    a stray log (``drive.out``, once) is found here, not by a reader."""
    import re
    import shutil
    import subprocess

    import pytest

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout (an sdist): nothing tells a kept file from a stray one")
    readme = (ROOT / "README.md").read_text()
    table = readme[readme.index("## Layout") :]
    named = {
        name.split("/")[0]
        for row in table.splitlines()
        if row.startswith("| `")
        for name in re.findall(r"`([^`]+)`", row.split(" | ")[0])
    }
    kept = subprocess.run(["git", "ls-files"], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    top = {path.split("/")[0] for path in kept.splitlines()}
    assert top - named == set()
    assert {"drive", "emulator", "dbc", "tests", "scripts", "pyproject.toml", "README.md"} <= top


def _rooms_imported(path: Path, top: str) -> set[str]:
    """The rooms of package ``top`` (its sub-packages, or its top-level modules) that the
    module at ``path`` imports."""
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in ast.walk(tree):
        names = (
            [a.name for a in node.names]
            if isinstance(node, ast.Import)
            else [node.module]
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
            else []
        )
        for name in names:
            parts = name.split(".")
            if parts[0] == top and len(parts) > 1:
                found.add(parts[1])
    return found


# each room of the emulator, and the rooms below it that it may import
EMULATOR_ROOMS = {
    "plants": {"plants"},  # pure numbers
    "drives": {"drives", "plants"},  # the drive's side of each protocol, on a plant
    "offline": {"offline", "drives", "plants"},  # the closed loop in simulated time
    "bus": {"bus", "drives"},  # the buses the drives are on, and their servers
}


def test_the_emulator_s_rooms_import_only_the_rooms_below_them() -> None:
    """emulator/: the plants at the bottom, the drives on them, the offline loop and the
    buses above the drives, the command line (cli.py) over all of it; no room imports one
    above it or beside it."""
    offenders = {}
    for room, allowed in EMULATOR_ROOMS.items():
        for p in (ROOT / "emulator" / room).glob("*.py"):
            wrong = _rooms_imported(p, "emulator") - allowed
            if wrong:
                offenders[str(p.relative_to(ROOT))] = sorted(wrong)
    assert offenders == {}
    loose = sorted(p.name for p in (ROOT / "emulator").glob("*.py"))
    assert loose == ["__init__.py", "__main__.py", "cli.py", "plots.py"]  # the rest lives in rooms


def test_the_protocol_machinery_knows_no_profile() -> None:
    """drive/protocol/: the frame and codec machinery (DBC codecs and layouts, E2E, drive
    time, replies, the profile's interface) below the profiles (drive/protocol/profiles/),
    each of which stands on it and on no other profile."""
    machinery = {
        p.name: sorted(m for m in _drive_modules(p) if m.startswith("drive.protocol.profiles"))
        for p in (ROOT / "drive" / "protocol").glob("*.py")
    }
    assert {k: v for k, v in machinery.items() if v} == {}
    # a profile may stand on its own tables (mit on mit_presets), on no other profile
    profiles = {
        p.name: sorted(
            m
            for m in _drive_modules(p)
            if m.startswith("drive.protocol.profiles") and not m.rsplit(".", 1)[-1].startswith(p.stem + "_")
        )
        for p in (ROOT / "drive" / "protocol" / "profiles").glob("*.py")
    }
    assert {k: v for k, v in profiles.items() if v} == {}
    assert len(profiles) >= 6  # builtin, odrive, cia402, mit, moteus and the package
