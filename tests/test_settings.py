"""Every setting checked by one rule, with one wording, from each of its three doors: a
settings file, Python, and the command line (``--set``)."""

from __future__ import annotations

import dataclasses
import signal
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import pytest
import yaml

from drive import cli as drive_cli
from drive.core.reference import REFERENCES
from drive.errors import ConfigError
from drive.settings.controller import AxisSettings, DriveSettings, ReferenceSettings, load_settings
from drive.settings.emulator import EmulatorSettings, load_emulator_settings
from drive.settings.options import choices_of
from drive.settings.schema import Checked, choices
from emulator import cli as emulator_cli
from emulator.plants import PLANTS

Build = Callable[[str, Any], dict[str, Any]]  # key, value -> the top-level mapping that sets it


def _inner(tp: Any) -> Iterator[tuple[type, bool]]:
    """The settings classes a field's type holds, each with whether it is a list of them."""
    for arg in get_args(tp) if get_origin(tp) in (typing.Union, type(int | None)) else (tp,):
        if isinstance(arg, type) and issubclass(arg, Checked):
            yield arg, False
        elif get_origin(arg) is list and issubclass(get_args(arg)[0], Checked):
            yield get_args(arg)[0], True


def _required(cls: type) -> dict[str, Any]:
    missing = dataclasses.MISSING
    return {
        f.name: 1 for f in dataclasses.fields(cls) if f.default is missing and f.default_factory is missing
    }


def reachable(top: type) -> list[tuple[type, str, Build]]:
    """Every settings class under ``top``, once, with the path of keys to it and how a
    mapping that sets one of its keys is made."""
    found: list[tuple[type, str, Build]] = [(top, "", lambda k, v: {k: v})]
    seen = {top}
    for cls, path, make in found:
        for f in dataclasses.fields(cls):
            for inner, is_list in _inner(get_type_hints(cls)[f.name]):
                if inner in seen:
                    continue
                seen.add(inner)
                req = _required(inner)

                def make_mapping(
                    k: str,
                    v: Any,
                    name: str = f.name,
                    make: Build = make,
                    req: Any = req,
                    many: bool = is_list,
                ) -> Any:
                    return make(name, [{**req, k: v}]) if many else make(name, {**req, k: v})

                found.append((inner, f"{path}{f.name}{'[0]' if is_list else ''}.", make_mapping))
    return found


def bad_value(cls: type, key: str) -> tuple[Any, str]:
    """A value outside ``key``'s range or choices, and the words every door says it in."""
    if key in choices(cls):
        return "nosuch", f"{key}: expected " + " or ".join(
            "null" if c is None else repr(c) for c in choices(cls)[key]
        ) + ", got 'nosuch'"
    low, high = cls.RANGES[key]  # type: ignore[attr-defined]
    hint = get_type_hints(cls)[key]
    whole = int in (get_args(hint) or (hint,)) and float not in (get_args(hint) or (hint,))
    value: Any = int(high) + 1 if whole else float(high) + 1.0
    words = f"expected a number from {low:g} to {high:g}, got {value!r}"
    if get_origin(hint) is list or list in [get_origin(a) for a in get_args(hint)]:
        return [value, low], f"{key}[0]: {words}"
    return value, f"{key}: {words}"


def cases() -> list[Any]:
    out = []
    for top in (DriveSettings, EmulatorSettings):
        for cls, path, make in reachable(top):
            keys = [*getattr(cls, "RANGES", {}), *choices(cls)]
            out += [pytest.param(top, cls, path, make, key, id=f"{top.__name__}:{path}{key}") for key in keys]
    return out


def as_flags(data: dict[str, Any], prefix: str = "") -> list[str]:
    """A nested mapping as ``--set`` flags: dotted keys down to a value that is not a mapping."""
    flags = []
    for k, v in data.items():
        if isinstance(v, dict):
            flags += as_flags(v, f"{prefix}{k}.")
        else:
            flags += ["--set", f"{prefix}{k}={yaml.safe_dump(v, default_flow_style=True).strip()}"]
            flags[-1] = flags[-1].removesuffix("\n...")
    return flags


@pytest.fixture
def signals_kept() -> Iterator[None]:
    """``drive run`` installs its signal handlers before it loads its settings."""
    kept = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)}
    yield
    for s, handler in kept.items():
        signal.signal(s, handler)


@pytest.mark.parametrize(("top", "cls", "path", "make", "key"), cases())
def test_every_setting_is_refused_alike_from_a_file_from_python_and_from_the_command_line(
    top: type,
    cls: type,
    path: str,
    make: Build,
    key: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    signals_kept: None,
) -> None:
    value, words = bad_value(cls, key)
    data = make(key, value)
    # Python: the class itself, the same words from the key on
    with pytest.raises(ConfigError) as python:
        cls(**{**_required(cls), key: value})
    assert str(python.value) == words
    # a file: the file and the path of keys in front of them
    settings = tmp_path / "settings.yaml"
    settings.write_text(yaml.safe_dump(data))
    load = load_settings if top is DriveSettings else load_emulator_settings
    with pytest.raises(ConfigError) as from_file:
        load(settings)
    assert str(from_file.value) == f"{settings}: {path}{words}"
    # the command line: --set, the same words again, exit 2
    program, main = ("drive", drive_cli.main) if top is DriveSettings else ("emulator", emulator_cli.main)
    assert main(["run", *as_flags(data)]) == 2
    said = capsys.readouterr().err.strip()
    assert said == f"{program}: error: the command line: {path}{words}"


def test_the_walk_reaches_every_settings_class() -> None:
    """A class the walk missed would go unchecked from its doors: every Checked class of
    the package is under one of the two programs' settings."""
    import drive.settings.controller
    import drive.settings.emulator
    import drive.settings.faults
    import drive.settings.plant
    import drive.settings.realtime

    modules = (
        drive.settings.controller,
        drive.settings.emulator,
        drive.settings.faults,
        drive.settings.plant,
        drive.settings.realtime,
    )
    defined = {
        obj
        for module in modules
        for obj in vars(module).values()
        if isinstance(obj, type) and issubclass(obj, Checked) and obj.__module__ == module.__name__
    }
    walked = {cls for top in (DriveSettings, EmulatorSettings) for cls, _, _ in reachable(top)}
    missing = {c for c in defined - walked if not any(issubclass(w, c) for w in walked)}  # bases: via theirs
    assert missing == set()
    assert len(cases()) > 60


def test_relations_between_fields_are_refused_in_the_same_words() -> None:
    with pytest.raises(ConfigError, match=r"^max_errors: expected fewer than window \(8\), got 8$"):
        DriveSettings(e2e=__import__("drive.settings.controller").settings.controller.E2ESettings(8, 8))
    with pytest.raises(ConfigError, match=r"^x\.yaml: e2e\.max_errors: expected fewer than window"):
        from drive.settings.schema import from_mapping

        from_mapping(DriveSettings, {"e2e": {"window": 4, "max_errors": 4}}, "x.yaml")
    with pytest.raises(ConfigError, match=r"^the command line: serve\.host: 0\.0\.0\.0 is not a loopback"):
        load_emulator_settings(None, {"serve": {"host": "0.0.0.0"}})


def test_the_command_lines_choices_are_the_settings_choices() -> None:
    assert set(choices_of(ReferenceSettings, "type")) == set(REFERENCES)
    assert choices_of(EmulatorSettings, "plant") == PLANTS


def test_set_lays_nested_keys_over_the_file(tmp_path: Path) -> None:
    from drive.settings.options import assignment, assignments

    settings = tmp_path / "s.yaml"
    settings.write_text("controller: {k1: 3.0, vartheta: 50.0}\nlog: {file: a.blf}\n")
    pairs = [assignment("controller.k1=7"), assignment("axes=[{node_id: 2}]"), assignment("profile=odrive")]
    s = load_settings(settings, assignments(pairs))
    assert (s.controller.k1, s.controller.vartheta, s.log.file) == (7.0, 50.0, "a.blf")
    assert [a.node_id for a in s.axis_list()] == [2] and s.profile == "odrive"
    with pytest.raises(
        ConfigError, match=r"^the command line: unknown key controller\.k11; did you mean k1\?"
    ):
        load_settings(settings, assignments([assignment("controller.k11=1")]))
    with pytest.raises(ConfigError, match=r"^the command line: --set a\.\.b: expected KEY"):
        assignments([("a..b", 1)])


def test_the_settings_give_their_codec_once() -> None:
    s = DriveSettings()
    assert s.codec is s.codec
    assert s.make_profile(0).codec is s.codec  # type: ignore[attr-defined]


def test_a_node_id_the_profile_cannot_address_is_refused_by_the_settings() -> None:
    with pytest.raises(
        ConfigError, match=r"^node_id: expected a number from 0 to 63 for profile odrive, got 64$"
    ):
        DriveSettings(profile="odrive", node_id=64)
    with pytest.raises(
        ConfigError, match=r"^the command line: axes\[1\]\.node_id: expected a number from 1 to 127"
    ):
        load_settings(None, {"profile": "cia402", "axes": [{"node_id": 1}, {"node_id": 0}]})
    with pytest.raises(
        ConfigError, match=r"^node_id: expected a number from 1 to 127 for profile cia402, got 0$"
    ):
        EmulatorSettings(profile="cia402", node_id=0)
    assert DriveSettings(profile="cia402", axes=[AxisSettings(1), AxisSettings(2)]).node_id == 0  # unused
