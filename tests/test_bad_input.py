"""Bad input: one line naming the file, key or value and what was expected; exit code 2.

One table: what a user (or an attacker) gives, and the line they must read.  ``{f}`` is
the settings file written from the case's text, ``{d}`` the test's folder.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from drive.errors import ConfigError
from drive.protocol.codec import DEFAULT_DBC
from tests.conftest import STATED, run_cli

# nested anchors: about 360 bytes that expand to 9**9 items
BOMB = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{','.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(8)
)

RUN = ("-m", "drive", "run", "--config", "{f}", "-i", "virtual", "-c", "nowhere")
EMU = ("-m", "emulator", "run", "--config", "{f}")

CASES: list[tuple[str, tuple[str, ...], str, str]] = [
    # (id, command, file text, expected line: a regex)
    ("malformed", RUN, "rate_hz: [1000\n", r"bad.yaml: malformed YAML at line 2"),
    (
        "unknown key",
        RUN,
        "rate_hz: 1000\nspeed: 3\n",
        r"bad.yaml: unknown key speed; did you mean max_speed\?",
    ),
    ("nested key", RUN, "controller:\n  kone: 3\n", r"bad.yaml: unknown key controller.kone"),
    ("type", RUN, "rate_hz: fast\n", r"bad.yaml: rate_hz: expected float, got 'fast'"),
    ("bits", RUN, "encoder_bits: 40\n", r"bad.yaml: encoder_bits: expected a number from 1 to 31, got 40"),
    ("k1 < 0", RUN, "controller:\n  k1: -1\n", r"bad.yaml: controller.k1: expected a number from 1e-06"),
    ("clock", RUN, "clock: sundial\n", r"bad.yaml: clock: expected 'drive' or 'local', got 'sundial'"),
    ("reference", RUN, "reference:\n  type: square\n", r"bad.yaml: reference.type: expected 'chirp'"),
    ("torque signal", RUN, "controller:\n  torque_limit: 5000\n", r"cannot hold the torque limit 5000 N m"),
    ("top list", RUN, "- a\n- b\n", r"bad.yaml: expected a mapping of keys at the top level, got list"),
    ("python tag", RUN, "!!python/object/apply:os.system ['echo owned']\n", r"YAML.*: tags are not allowed"),
    ("rate tiny", RUN, "rate_hz: 1e-300\n", r"bad.yaml: rate_hz: expected a number from 1 to 20000"),
    ("rate huge", RUN, "rate_hz: 1e308\n", r"bad.yaml: rate_hz: expected a number from 1 to 20000"),
    ("rate 1e9", RUN, "rate_hz: 1.0e9\n", r"bad.yaml: rate_hz: expected a number from 1 to 20000"),
    ("duration inf", RUN, "duration_s: .inf\n", r"bad.yaml: duration_s: expected a finite number, got inf"),
    ("duration huge", RUN, "duration_s: 1e308\n", r"bad.yaml: duration_s: expected a number from 0.001"),
    (
        "window inf",
        RUN,
        "controller: {excitation_window: .inf}\n",
        r"controller.excitation_window: expected a fin",
    ),
    ("rated inf", RUN, "profile: cia402\nrated_torque: .inf\n", r"bad.yaml: rated_torque: expected a finite"),
    (
        "eds missing",
        RUN,
        "profile: cia402\nnode_id: 1\ncia402: {eds: nowhere.eds}\n",
        r"bad.yaml: cia402.eds: nowhere.eds: no such file \(the drive's EDS\)",
    ),
    (
        "eds garbage",
        RUN,
        "profile: cia402\nnode_id: 1\ncia402: {eds: '{d}/text.blf'}\n",
        r"cia402.eds: .*text.blf: not a readable EDS file: Cannot import from the 'blf' format",
    ),
    (
        "pdo mapping",
        RUN,
        "profile: cia402\ncia402: {pdo_mapping: often}\n",
        r"bad.yaml: cia402.pdo_mapping: expected 'write' or 'check', got 'often'",
    ),
    (
        "heartbeat 0",
        RUN,
        "profile: cia402\ncia402: {heartbeat_ms: 0}\n",
        r"bad.yaml: cia402.heartbeat_ms: expected",
    ),
    (
        "odrive firmware",
        RUN,
        "profile: odrive\nfirmware: '0.4'\n",
        r"bad.yaml: firmware: expected '0.5.6' or '0.6', got '0.4'",
    ),
    (
        "emulator quirk",
        EMU,
        "profile: cia402\nnode_id: 1\ncia402: {statusword_lag: 99}\n",
        r"bad.yaml: cia402.statusword_lag: expected a number from 0 to 16, got 99",
    ),
    ("max_speed < 0", RUN, "max_speed: -1\n", r"bad.yaml: max_speed: expected a number from 0.001 to 100000"),
    ("max_speed inf", RUN, "max_speed: .inf\n", r"bad.yaml: max_speed: expected a finite number"),
    ("enable < 0", RUN, "enable_timeout_s: -1\n", r"bad.yaml: enable_timeout_s: expected a number from 0.01"),
    (
        "timeout huge",
        RUN,
        "feedback_timeout_ticks: 1000000\n",
        r"feedback_timeout_ticks: expected a number from 1",
    ),
    ("k1 huge", RUN, "controller: {k1: 1e308}\n", r"bad.yaml: controller.k1: expected a number from"),
    (
        "inertia huge",
        RUN,
        "controller: {inertia: 1e308}\n",
        r"bad.yaml: controller.inertia: expected a number",
    ),
    ("alpha1 huge", RUN, "controller: {alpha1: 1e308}\n", r"bad.yaml: controller.alpha1: expected a number"),
    ("bandwidth < 0", RUN, "controller: {bandwidth: -5}\n", r"bad.yaml: controller.bandwidth: expected a"),
    (
        "bandwidth and poles",
        RUN,
        "controller: {bandwidth: 100, poles: [-1, -2]}\n",
        r"bad.yaml: controller.bandwidth: expected either bandwidth or poles, got both",
    ),
    ("terms gain", RUN, "controller: {terms: {gain: .inf}}\n", r"controller.terms.gain: expected a finite"),
    (
        "terms harmonics",
        RUN,
        "controller: {terms: {cogging_periods: 14, cogging_harmonics: 0}}\n",
        r"bad.yaml: controller.terms.cogging_harmonics: expected a number from 1 to 16",
    ),
    ("terms load", RUN, "controller: {terms: {load: maybe}}\n", r"controller.terms.load: expected bool"),
    (
        "terms initial of a term not asked for",
        RUN,
        "controller: {terms: {load: true, initial: {gravity_sin: 1}}}\n",
        r"bad.yaml: controller.terms.initial.gravity_sin: expected one of the terms asked for \['load'\]",
    ),
    (
        "terms initial not a number",
        RUN,
        "controller: {terms: {load: true, initial: {load: .nan}}}\n",
        r"bad.yaml: controller.terms.initial.load: expected a finite number, got nan",
    ),
    (
        "terms hydraulic",
        RUN,
        "controller: {hydraulic: {a1: 1, a2: 1, a3: 1}, terms: {load: true}}\n",
        r"bad.yaml: controller.terms: expected none with hydraulic",
    ),
    (
        "theta1 inf",
        RUN,
        "controller: {initial_theta1: .inf}\n",
        r"controller.initial_theta1: expected a finite",
    ),
    (
        "amplitude",
        RUN,
        "reference: {type: sine, params: {amplitude: .inf}}\n",
        r"params.amplitude: expected a fin",
    ),
    (
        "duplicate",
        RUN,
        "rate_hz: 100\nrate_hz: 200\n",
        r"bad.yaml: malformed YAML: key 'rate_hz' given twice",
    ),
    ("anchors", RUN, BOMB, r"bad.yaml: malformed YAML: more than 32 aliases"),
    (
        "log format",
        RUN,
        "log: {file: /dev/full}\n",
        r"/dev/full: the suffix picks the log format; expected one",
    ),
    ("log txt", RUN, "log: {file: '{d}/x.txt'}\n", r"x.txt: the suffix picks the log format"),
    (
        "log folder",
        RUN,
        "log: {file: '{d}/bad.yaml/x.blf'}\n",
        r"x.blf: cannot write there \(bad.yaml is not a writable folder\)",
    ),
    (
        "no bus",
        ("-m", "drive", "run", "--config", "{f}"),
        "duration_s: 1\n",
        r"no CAN bus configured: give one",
    ),
    ("bus type", ("-m", "drive", "run", "--config", "{f}"), "bus: {interface: nosuch}\n", r"nosuch"),
    ("emu rate inf", EMU, "rate_hz: .inf\n", r"bad.yaml: rate_hz: expected a finite number, got inf"),
    ("emu rate tiny", EMU, "rate_hz: 1e-300\n", r"bad.yaml: rate_hz: expected a number from 1 to 20000"),
    ("emu duration inf", EMU, "duration_s: .inf\n", r"bad.yaml: duration_s: expected a finite number"),
    ("emu duration < 0", EMU, "duration_s: -5\n", r"bad.yaml: duration_s: expected a number from 0.001"),
    ("emu watchdog inf", EMU, "watchdog_ms: .inf\n", r"bad.yaml: watchdog_ms: expected a finite number"),
    (
        "emu watchdog huge",
        EMU,
        "watchdog_ms: 1e12\n",
        r"bad.yaml: watchdog_ms: expected a number from 0.01 to 60000",
    ),
    ("emu position huge", EMU, "initial_position: 1e308\n", r"bad.yaml: initial_position: expected a number"),
    ("emu position inf", EMU, "initial_position: .inf\n", r"bad.yaml: initial_position: expected a finite"),
    ("emu bus type", EMU, "bus: {interface: nosuch}\n", r"nosuch"),
    ("emu plant", EMU, "plant: dahl\n", r"bad.yaml: plant: expected 'coulomb' or 'lugre' or 'hydraulic'"),
    (
        "emu drop rate",
        EMU,
        "faults:\n  drop_rate: 2\n",
        r"faults.drop_rate: expected a number from 0 to 1, got 2.0",
    ),
    ("emu any host", EMU, "serve: {host: 0.0.0.0}\n", r"serve.host: 0.0.0.0 is not a loopback address"),
    ("tune empty", ("-m", "drive", "tune", "{d}/empty.blf"), "", r"empty.blf: empty file, no frames"),
    ("tune not blf", ("-m", "drive", "tune", "{d}/text.blf"), "", r"text.blf: not a readable .blf log"),
    ("tune not mcap", ("-m", "drive", "tune", "{d}/text.mcap"), "", r"text.mcap: not a readable .mcap log"),
    ("foxglove address", RUN, "log:\n  foxglove: here:there\n", r"log.foxglove: expected HOST:PORT"),
    ("foxglove port", RUN, "log:\n  foxglove: ':70000'\n", r"bad.yaml: log.foxglove: expected a port in 0"),
    ("tune fifo", ("-m", "drive", "tune", "{d}/fifo.blf"), "", r"fifo.blf: a FIFO, not a file \(a traffic"),
    ("tune device", ("-m", "drive", "tune", "/dev/zero"), "", r"/dev/zero: a character device, not a file"),
    ("report fifo", ("-m", "drive", "report", "{d}/folder"), "", r"traffic.blf: a FIFO, not a file"),
    (
        "record json",
        ("-m", "drive", "tune", "{d}/rec.blf"),
        "",
        r"rec.blf.run.json: not a run record \(JSON\)",
    ),
    (
        "record format",
        ("-m", "drive", "tune", "{d}/old.blf"),
        "",
        r"old.blf.run.json: not a run record of format 1 \(expected a settings mapping\)",
    ),
    (
        "record settings",
        ("-m", "drive", "tune", "{d}/lies.blf"),
        "",
        r"lies.blf.run.json: rate_hz: expected a number from 1 to 20000, got -1",
    ),
    (
        "tune k1",
        ("-m", "drive", "tune", "{d}/text.blf", "--k1", "-1"),
        "",
        r"--k1: expected a number from 1e-06",
    ),
    (
        "simulate duration",
        ("-m", "emulator", "simulate", "--duration", "-5"),
        "",
        r"--duration: expected a num",
    ),
    ("simulate rate", ("-m", "emulator", "simulate", "--rate", "0"), "", r"--rate: expected a number from 1"),
    (
        "demo duration",
        ("-m", "drive", "demo", "--duration", "-1", "--out", "{d}/run"),
        "",
        r"--duration: expec",
    ),
    (
        "demo log",
        ("-m", "drive", "demo", "--log", "x.txt", "--out", "{d}/run"),
        "",
        r"x.txt: the suffix picks",
    ),
    # MIT mode and moteus: the motor's ranges, ids, clock and the bus they need
    (
        "mit ranges",
        RUN,
        "profile: mit\nnode_id: 1\n",
        r"bad.yaml: mit: expected a preset, one of docs/protocols.md's 26 \(ak80-9, dm-j4310 ...\), or p_max",
    ),
    (
        "mit preset",
        RUN,
        "profile: mit\nnode_id: 1\nmit: {preset: ak99}\n",
        r"bad.yaml: mit.preset: expected one of",
    ),
    (
        "mit reply length",
        RUN,
        "profile: mit\nnode_id: 1\nmit: {preset: ak80-9, reply_length: 5}\n",
        r"mit.reply_length: expected 6 or 7 or 8 or null, got 5",
    ),
    ("mit id", RUN, "profile: mit\nmit: {preset: ak80-9}\n", r"node_id: expected a number from 1 to 127"),
    (
        "mit reply id",
        RUN,
        "profile: mit\nnode_id: 1\nmit: {preset: ak80-9, reply_id: 1}\n",
        r"reply_id 1 is the motor's own id",
    ),
    (
        "mit t_max",
        RUN,
        "profile: mit\nnode_id: 1\nmit: {preset: ak80-9, t_max: -3}\n",
        r"mit.t_max: expected a number from 0.001",
    ),
    (
        "mit clock",
        RUN,
        "profile: mit\nnode_id: 1\nmit: {preset: ak80-9}\nclock: drive\n",
        r"clock: a mit drive",
    ),
    (
        "mit torque",
        (*RUN, "-i", "emulator", "-c", "default"),
        "profile: mit\nnode_id: 1\nmit: {preset: ak80-9}\ncontroller: {torque_limit: 50}\n",
        r"torque limit 50 N m is beyond the motor's T_MAX of 18 N m",
    ),
    ("moteus id", RUN, "profile: moteus\nnode_id: 0\n", r"node_id: expected a number from 1 to 126"),
    (
        "moteus broadcast id",
        RUN,
        "profile: moteus\nnode_id: 127\n",
        r"node_id: expected a number from 1 to 126",
    ),
    (
        "moteus classic bus",
        (*RUN, "-i", "emulator", "-c", "default"),
        "profile: moteus\nnode_id: 1\n",
        r"profile moteus speaks CAN FD, and the bus \(emulator defaults\) is classic CAN",
    ),
    (
        "moteus csv log",
        (*RUN, "-i", "emulator", "-c", "default", "--set", "bus.fd=true", "--log", "{d}/m.csv"),
        "profile: moteus\nnode_id: 1\n",
        r"m.csv: a .csv log drops CAN FD frames or their flags",
    ),
    (
        "moteus over socketcand",
        ("-m", "emulator", "run", "--config", "{f}"),
        "profile: moteus\nnode_id: 1\nserve: {port: 0}\n",
        r"a moteus speaks CAN FD: serve it with protocol: remote",
    ),
    (
        "fd over socketcand",
        ("-m", "emulator", "run", "--config", "{f}"),
        "serve: {port: 0, data_bitrate: 5000000}\n",
        r"serve.data_bitrate: socketcand carries no CAN FD frame",
    ),
]


# these through a process of their own, as a user meets them; the rest in this one (the same
# main(), its exit code and its stderr; a process each would cost half a minute of start-ups)
IN_A_PROCESS = {"malformed", "python tag", "mit ranges", "moteus classic bus"}


def test_some_cases_run_through_a_process_of_their_own() -> None:
    assert IN_A_PROCESS.issubset(c[0] for c in CASES)


def run_main(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m drive|emulator ARGS`` run in this process: its exit code and stderr."""
    assert args[0] == "-m" and args[1] in ("drive", "emulator"), args
    main = importlib.import_module(f"{args[1]}.cli").main
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(list(args[2:]))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


@pytest.mark.parametrize(("command", "text", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, request: pytest.FixtureRequest, command: tuple[str, ...], text: str, expected: str
) -> None:
    settings = tmp_path / "bad.yaml"
    settings.write_text(text.replace("{d}", str(tmp_path)))
    (tmp_path / "empty.blf").write_bytes(b"")
    (tmp_path / "text.blf").write_text("not a log\n")
    (tmp_path / "text.mcap").write_text("not a log\n")
    os.mkfifo(tmp_path / "fifo.blf")  # a reader that opened it would wait for a writer forever
    (tmp_path / "folder").mkdir()
    os.mkfifo(tmp_path / "folder" / "traffic.blf")
    for name, record in (
        ("rec", "{not json"),
        ("old", '{"format": 0}'),
        ("lies", '{"format": 1, "settings": {"rate_hz": -1}}'),
    ):
        (tmp_path / f"{name}.blf").write_text("not a log\n")
        (tmp_path / f"{name}.blf.run.json").write_text(record)
    args = [a.replace("{f}", str(settings)).replace("{d}", str(tmp_path)) for a in command]
    case = request.node.callspec.id
    proc = run_cli(*args, timeout=60) if case in IN_A_PROCESS else run_main(*args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert re.match(r"(drive|emulator): error: ", lines[0]), lines[0]
    assert len(lines[0]) < 200, lines[0]
    assert re.search(expected, lines[0]), lines[0]
    assert not (tmp_path / "run").exists()  # nothing was created before the check


def test_a_huge_settings_file_is_refused_without_reading_it_whole(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text("controller:\n  poles: [" + ", ".join(["-1.0"] * 400_000) + "]\n")
    proc = run_cli("-m", "drive", "run", "--config", str(path), "-i", "virtual", "-c", "x", timeout=60)
    assert proc.returncode == 2
    assert re.fullmatch(
        r"drive: error: \S+big.yaml: more than 1048576 bytes; a settings file is at most that\n", proc.stderr
    )


def test_dbc_missing_a_signal_is_named(tmp_path: Path) -> None:
    dbc = tmp_path / "drive.dbc"
    dbc.write_text(DEFAULT_DBC.read_text().replace("SG_ Position :", "SG_ Pos :"))
    settings = tmp_path / "bad.yaml"
    settings.write_text(f"dbc: {dbc}\n")
    proc = run_cli(*[a.replace("{f}", str(settings)) for a in RUN])
    assert proc.returncode == 2
    assert "message 'EncoderFeedback' has no signal 'Position' (role feedback)" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_dbc_parse_error_is_printed_escaped(tmp_path: Path) -> None:
    dbc = tmp_path / "evil.dbc"
    dbc.write_bytes(b"BO_ \x1b[31mred\x1b[0m \x07 garbage\n")
    settings = tmp_path / "bad.yaml"
    settings.write_text(f"dbc: {dbc}\n")
    proc = run_cli(*[a.replace("{f}", str(settings)) for a in RUN])
    assert proc.returncode == 2
    assert "\x1b" not in proc.stderr and "\x07" not in proc.stderr
    assert "evil.dbc: not a valid DBC file" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_port_in_use_is_named(tmp_path: Path) -> None:
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        settings = tmp_path / "emu.yaml"
        settings.write_text(f"serve: {{host: 127.0.0.1, port: {port}}}\n")
        proc = run_cli("-m", "emulator", "run", "--config", str(settings), timeout=60)
    finally:
        taken.close()
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"emulator: error: serve: port {port} on 127.0.0.1 is already in use"


def test_missing_config_file(tmp_path: Path) -> None:
    proc = run_cli("-m", "drive", "run", "--config", str(tmp_path / "none.yaml"))
    assert proc.returncode == 2
    assert "none.yaml: no such file (a settings file)" in proc.stderr


def test_a_socketcan_bitrate_other_than_the_interfaces_is_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As ``ip -details -json`` reports a CAN adapter at 500 kbit/s (the interface and ``ip``
    are stand-ins: this machine's kernel has no CAN)."""
    from drive.base import bus

    net = tmp_path / "net" / "can0"
    net.mkdir(parents=True)
    (net / "flags").write_text("0x40c1\n")  # up
    fake = tmp_path / "bin"
    fake.mkdir()
    bittiming = {"bittiming": {"bitrate": 500000}}
    link = {"ifname": "can0", "linkinfo": {"info_kind": "can", "info_data": bittiming}}
    shown = json.dumps([link])
    (fake / "ip").write_text(f"#!/bin/sh\necho '{shown}'\n")
    (fake / "ip").chmod(0o755)
    monkeypatch.setattr(bus, "SYS_NET", tmp_path / "net")
    monkeypatch.setenv("PATH", f"{fake}:{os.environ['PATH']}")
    with pytest.raises(ConfigError) as caught:
        bus.open_bus({"interface": "socketcan", "channel": "can0", "bitrate": 1000000})
    assert str(caught.value) == (
        "CAN bus (interface socketcan, channel can0, bitrate 1000000): can0 runs at 500000 bit/s, not the "
        "1000000 asked for (ip link set can0 down; ip link set can0 up type can bitrate 1000000)"
    )


def _run_on_server(port: int, channel: str) -> subprocess.CompletedProcess[str]:
    """``drive run`` joined to a socketcand server on 127.0.0.1."""
    return run_cli(
        "-m", "drive", "run", "-i", "socketcand", "-c", f"socketcand://127.0.0.1:{port}/{channel}", *STATED
    )


def test_a_socketcand_channel_the_server_does_not_serve_is_named(tmp_path: Path) -> None:
    from emulator.bus.hub import Hub
    from emulator.bus.server import SocketcandServer

    server = SocketcandServer(Hub(), "127.0.0.1", 0).start()
    try:
        proc = _run_on_server(server.port, "vcan0")
    finally:
        server.close()
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith(
        "drive: error: cannot open the CAN bus (interface socketcand, channel vcan0): Expected '< ok >' got: "
        "'< error could not open bus 'vcan0': this server serves 'emulator' >'"
    )


@pytest.mark.parametrize(
    "make, said",
    [
        (lambda p: os.mkfifo(p), "a FIFO, not a file (a settings file)"),
        (lambda p: os.symlink("/dev/zero", p), "a character device, not a file (a settings file)"),
        (lambda p: p.mkdir(), "a folder, not a file (a settings file)"),
    ],
)
def test_a_settings_file_that_is_no_file_is_refused_at_once(tmp_path: Path, make: Any, said: str) -> None:
    """A FIFO would hang the reader, /dev/zero would read until memory runs out."""
    path = tmp_path / "settings.yaml"
    make(path)
    for program in ("drive", "emulator"):
        proc = run_cli("-m", program, "run", "--config", str(path), timeout=30)
        assert proc.returncode == 2
        assert proc.stderr == f"{program}: error: {path}: {said}\n"


def test_a_dbc_or_eds_that_is_no_file_is_refused_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "drive.dbc"
    os.mkfifo(fifo)
    settings = tmp_path / "s.yaml"
    settings.write_text("dbc: /dev/zero\n")
    proc = run_cli("-m", "drive", "run", "--config", str(settings), "-i", "virtual", "-c", "x", timeout=30)
    assert proc.returncode == 2
    assert proc.stderr == "drive: error: /dev/zero: a character device, not a file (a DBC file)\n"
    settings.write_text(f"dbc: {fifo}\n")
    proc = run_cli("-m", "drive", "run", "--config", str(settings), "-i", "virtual", "-c", "x", timeout=30)
    assert proc.stderr == f"drive: error: {fifo}: a FIFO, not a file (a DBC file)\n"
    settings.write_text(f"profile: cia402\nnode_id: 1\ncia402: {{eds: {fifo}}}\n")
    proc = run_cli("-m", "drive", "run", "--config", str(settings), "-i", "virtual", "-c", "x", timeout=30)
    assert proc.returncode == 2
    assert (
        proc.stderr == f"drive: error: {settings}: cia402.eds: {fifo}: a FIFO, not a file (the drive's EDS)\n"
    )


def test_yaml_nested_ten_thousand_deep_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_text("a: " + "[" * 10_000 + "]" * 10_000 + "\n")
    proc = run_cli("-m", "drive", "run", "--config", str(path), timeout=30)
    assert proc.returncode == 2
    assert re.fullmatch(
        r"drive: error: \S+deep.yaml: malformed YAML: nested deeper than 32 levels\n", proc.stderr
    ), proc.stderr


def _silent_server(greeted: int = 0) -> tuple[socket.socket, threading.Event]:
    """A TCP server on 127.0.0.1 that greets its first ``greeted`` connections as socketcand
    does and then says not a word; the event is set once it holds a silent one."""
    server = socket.create_server(("127.0.0.1", 0))
    taken = threading.Event()
    held: list[socket.socket] = []

    def accept() -> None:
        with contextlib.suppress(OSError):
            while True:
                held.append(server.accept()[0])
                if len(held) <= greeted:
                    held[-1].sendall(b"< hi >")
                else:
                    taken.set()

    threading.Thread(target=accept, daemon=True).start()
    return server, taken


def test_a_full_server_is_named_full() -> None:
    from emulator.bus.hub import Hub
    from emulator.bus.server import SocketcandServer

    server = SocketcandServer(Hub(), "127.0.0.1", 0, max_clients=1).start()
    held = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    try:
        assert held.recv(64) == b"< hi >"
        proc = _run_on_server(server.port, "emulator")
    finally:
        held.close()
        server.close()
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "drive: error: CAN bus (interface socketcand, channel emulator): the socketcand server on "
        f"127.0.0.1:{server.port} refused the connection: server full (1 of 1 clients)"
    )


def test_a_server_that_never_greets_is_not_waited_for_forever() -> None:
    server, _ = _silent_server()
    port = server.getsockname()[1]
    try:
        proc = _run_on_server(port, "emulator")
    finally:
        server.close()
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"drive: error: CAN bus (interface socketcand, channel emulator): 127.0.0.1:{port} took the "
        "connection and said nothing for 2 s: not a socketcand server (expected '< hi >')"
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_loading_ends_the_command_at_once(sig: signal.Signals) -> None:
    """Blocked in python-can's wait for a server's greeting, which has no bound (the
    server greeted the controller's probe, not the bus): the signal ends the command there,
    rather than being noted for a loop that never starts."""
    server, taken = _silent_server(greeted=1)
    port = server.getsockname()[1]
    args = [
        "-m",
        "drive",
        "run",
        "-i",
        "socketcand",
        "-c",
        f"socketcand://127.0.0.1:{port}/emulator",
        *STATED,
    ]
    proc = subprocess.Popen([sys.executable, *args], stderr=subprocess.PIPE, text=True)
    try:
        assert taken.wait(60), "the controller never connected"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        server.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert err.strip() == f"drive: stopped by {sig.name} before the run began: no drive was commanded"


@pytest.mark.parametrize("command", ["run", "clear-fault"])
def test_a_cia402_drive_that_is_not_there_is_one_line(tmp_path: Path, command: str) -> None:
    """No SDO answer: the set-up's own line, not python-canopen's log of its abort too."""
    settings = tmp_path / "cia.yaml"
    settings.write_text("profile: cia402\nnode_id: 1\nrated_torque: 1.0\ncontroller: {torque_limit: 1.0}\n")
    proc = run_cli(
        "-m", "drive", command, "--config", str(settings), "-i", "virtual", "-c", f"none-{command}"
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "drive: error: CiA 402 node 1: reading 0x1000: no SDO answer (No SDO response received); is the "
        "drive on the bus, at this node id and bit rate?"
        + ("; zero torque sent, not acknowledged within 0.2 s by axis0" if command == "run" else "")
    )
    assert len(proc.stderr.strip().splitlines()) == 1


def test_an_interface_whose_package_is_missing_names_the_package(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The moteus pair's bus is python-can-remote's: without that package ``-i remote`` was
    python-can's list of 24 interfaces, and the settings file's "Unknown interface type"."""
    import can

    from drive.base.bus import open_bus
    from drive.cli import main

    without = frozenset(can.interfaces.VALID_INTERFACES - {"remote"})
    for module in (can, can.util, can.interfaces):
        monkeypatch.setattr(module, "VALID_INTERFACES", without)
    said = "interface 'remote' is python-can-remote's, which is not installed: pip install python-can-remote"
    with pytest.raises(SystemExit) as exit_:
        main(["run", "-i", "remote", "-c", "ws://127.0.0.1:9/emulator", "--duration", "1"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        f"drive: error: argument -i/--interface: {said} (see drive run --help)"
    ]
    bus = "CAN bus (interface remote, channel ws://127.0.0.1:9/emulator)"
    with pytest.raises(ConfigError, match=f"^{re.escape(f'{bus}: {said}')}$"):
        open_bus({"interface": "remote", "channel": "ws://127.0.0.1:9/emulator"})
