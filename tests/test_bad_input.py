"""Bad input: one line naming the file, key or value and what was expected; exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from drive.protocol.codec import DEFAULT_DBC
from tests.conftest import run_cli


def drive_run(tmp_path: Path, text: str) -> tuple[int, str]:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = run_cli("-m", "drive", "run", "--config", str(path), "-i", "virtual", "-c", "nowhere")
    return proc.returncode, proc.stderr


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("rate_hz: [1000\n", r"bad.yaml: malformed YAML at line 2"),
        ("rate_hz: 1000\nspeed: 3\n", r"bad.yaml: unknown key speed; expected one of"),
        ("controller:\n  kone: 3\n", r"bad.yaml: unknown key controller.kone"),
        ("rate_hz: fast\n", r"bad.yaml: rate_hz: expected float, got 'fast'"),
        ("encoder_bits: 40\n", r"bad.yaml: config: encoder_bits must be between 1 and 31, got 40"),
        ("controller:\n  k1: -1\n", r"bad.yaml: observer k1 must be a finite number > 0, got -1.0"),
        ("clock: sundial\n", r"bad.yaml: clock: expected 'drive' or 'local', got 'sundial'"),
        ("reference:\n  type: square\n", r"bad.yaml: reference.type: expected 'chirp' or 'step-ramp'"),
        ("controller:\n  torque_limit: 5000\n", r"cannot hold the torque limit 5000 N m"),
        ("- a\n- b\n", r"bad.yaml: expected a mapping of keys at the top level, got list"),
        ("!!python/object/apply:os.system ['echo owned']\n", r"bad.yaml: malformed YAML"),
    ],
)
def test_bad_settings_are_one_line_and_exit_2(tmp_path: Path, text: str, expected: str) -> None:
    code, err = drive_run(tmp_path, text)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("drive: error: ")
    import re

    assert re.search(expected, lines[0]), lines[0]


def test_dbc_missing_a_signal_is_named(tmp_path: Path) -> None:
    dbc = tmp_path / "drive.dbc"
    dbc.write_text(DEFAULT_DBC.read_text().replace("SG_ Position :", "SG_ Pos :"))
    code, err = drive_run(tmp_path, f"dbc: {dbc}\n")
    assert code == 2
    assert "message 'EncoderFeedback' has no signal 'Position' (role feedback)" in err
    assert len(err.strip().splitlines()) == 1


def test_emulator_bad_settings(tmp_path: Path) -> None:
    path = tmp_path / "emu.yaml"
    path.write_text("plant: dahl\n")
    proc = run_cli("-m", "emulator", "run", "--config", str(path))
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"emulator: error: {path}: plant: expected 'coulomb' or 'lugre' or 'hydraulic', got 'dahl'"
    )
    path.write_text("faults:\n  drop_rate: 2\n")
    proc = run_cli("-m", "emulator", "run", "--config", str(path))
    assert proc.returncode == 2
    assert "faults: drop_rate must be between 0 and 1, got 2.0" in proc.stderr


def test_missing_config_file(tmp_path: Path) -> None:
    proc = run_cli("-m", "drive", "run", "--config", str(tmp_path / "none.yaml"))
    assert proc.returncode == 2
    assert "none.yaml: cannot read: No such file or directory" in proc.stderr
