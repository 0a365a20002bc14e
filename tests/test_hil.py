"""Hardware in the loop on virtual buses: lockstep equals the offline loop, sequences, logs."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from drive.core.controller import AdaptiveController
from drive.protocol.codec import Codec
from drive.protocol.profiles.builtin import BuiltinProfile
from drive.runtime.app import run_controller, run_loop
from drive.runtime.axis import Axis
from drive.runtime.run import Run, make_loop
from drive.runtime.traffic_log import TrafficLog
from drive.settings.controller import DriveSettings, load_settings
from drive.settings.emulator import EmulatorSettings
from emulator.drives.node import DriveNode
from emulator.offline.simulate import Scenario, simulate
from tests.conftest import EMULATED_MOTOR, run_cli

DURATION = 3.0


def offline(settings: DriveSettings, codec: Codec) -> tuple[float, float]:
    sc = Scenario(
        plant="lugre",
        reference=settings.reference.type,
        duration=settings.duration_s or DURATION,
        controller=settings.controller_config(codec.torque_resolution),
        encoder_bits=settings.encoder_bits,
        x1_0=EmulatorSettings().initial_position,
        x2_0=EmulatorSettings().initial_velocity,
    )
    s = simulate(sc).series
    return float(s["theta1_hat"][-1]), float(s["theta2_hat"][-1])


def run_in_process(
    channel: str, make_bus: Callable[[str], can.BusABC], log: Callable[[can.Message], None] | None = None
) -> tuple[dict[str, Any], AdaptiveController, DriveNode, DriveSettings, Codec]:
    codec = Codec()
    settings = load_settings(
        None, {"duration_s": DURATION, "controller": {"k1": 3.0}, "feedback_wait_s": 5.0}
    )
    node = DriveNode(EmulatorSettings(mode="lockstep"), make_bus(channel), codec)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    try:
        axes = [Axis(BuiltinProfile(codec, settings.encoder_bits), ctrl)]
        summary = run_loop(Run(settings, make_loop(settings, make_bus(channel), axes, codec.telemetry, log)))
    finally:
        node.stop.set()
        thread.join(timeout=5)
    return summary, ctrl, node, settings, codec


def test_lockstep_on_virtual_bus_reproduces_offline_loop(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, ctrl, node, settings, codec = run_in_process("hil-a", virtual_buses)
    assert summary.error is None
    assert summary.ticks == round(DURATION * 1000)
    th1, th2 = offline(settings, codec)
    assert ctrl.observer.theta1_hat == pytest.approx(th1, abs=1e-9)
    assert ctrl.observer.theta2_hat == pytest.approx(th2, abs=1e-9)
    assert node.stats.invalid_commands == 0


def test_enable_first_then_zero_torque_and_disable_last(virtual_buses: Callable[[str], can.BusABC]) -> None:
    sniffer = virtual_buses("hil-b")
    run_in_process("hil-b", virtual_buses)
    codec = Codec()
    frames = []
    while (msg := sniffer.recv(0.0)) is not None:
        frames.append(msg)
    sent = [
        m
        for m in frames
        if m.arbitration_id in (codec.command.frame_id, codec.control.frame_id, *codec.telemetry.ids)
    ]
    assert codec.decode(sent[0].arbitration_id, sent[0].data).command == "Enable"  # type: ignore[union-attr]
    last_command, last_control = sent[-2], sent[-1]
    assert last_command.arbitration_id == codec.command.frame_id
    assert codec.command.decode(last_command.data).torque == 0.0
    assert codec.decode(last_control.arbitration_id, last_control.data).command == "Disable"  # type: ignore[union-attr]
    assert codec.decode(frames[-1].arbitration_id, frames[-1].data).state == "Disabled"  # type: ignore[union-attr]


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".csv"])
def test_logged_run_reads_back_frame_for_frame(
    suffix: str, tmp_path: Path, virtual_buses: Callable[[str], can.BusABC]
) -> None:
    path = tmp_path / f"traffic{suffix}"
    seen: list[can.Message] = []
    log = TrafficLog(path)

    def record(msg: can.Message) -> None:
        seen.append(msg)
        log(msg)

    try:
        run_in_process(f"hil-log{suffix}", virtual_buses, log=record)
    finally:
        log.close()
    back = list(can.LogReader(str(path)))
    assert len(back) == len(seen) > 2 * round(DURATION * 1000)
    for a, b in zip(seen, back, strict=True):
        assert (a.arbitration_id, bytes(a.data)) == (b.arbitration_id, bytes(b.data))


def test_lockstep_with_emulator_process_reproduces_offline_loop(
    emulator_process: Callable[..., Any], tmp_path: Path
) -> None:
    _, url = emulator_process(mode="lockstep")
    log = tmp_path / "run.blf"
    overrides = {
        "duration_s": DURATION,
        "controller": {"k1": 3.0, **EMULATED_MOTOR},
        "log": {"file": str(log)},
        "feedback_wait_s": 5.0,
    }
    summary = run_controller(None, overrides, {"interface": "socketcand", "channel": url}, threading.Event())
    assert summary.error is None, summary
    settings = load_settings(None, overrides)
    th1, th2 = offline(settings, Codec())
    assert summary.theta1_hat == pytest.approx(th1, abs=1e-9)
    assert summary.theta2_hat == pytest.approx(th2, abs=1e-9)
    assert summary.log_frames == len(list(can.LogReader(str(log))))


def test_realtime_run_ends_without_watchdog_fault(emulator_process: Callable[..., Any]) -> None:
    emu, url = emulator_process(mode="realtime", watchdog_ms=250.0)
    summary = run_controller(
        None,
        {"duration_s": 2.0, "feedback_timeout_ticks": 100, "controller": EMULATED_MOTOR},
        {"interface": "socketcand", "channel": url},
        threading.Event(),
    )
    report = emu.stop()
    assert summary.error is None, summary
    assert summary.ticks == 2000
    assert report["watchdog_faults"] == 0
    assert report["state"] == "Disabled"


def test_drive_demo_command(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = run_cli("-m", "drive.cli", "demo", "--duration", "1", "--lockstep", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in (
        "log_file",
        "ticks",
        "overruns",
        "watchdog_faults",
        "jitter_p99_us",
        "tick_compute_p99_us",
        "theta1_hat",
        "theta2_hat",
        "rms_tracking_error",
    ):
        assert key in summary, key
    assert summary["ticks"] == 1000
    assert summary["watchdog_faults"] == 0
    assert Path(summary["log_file"]).exists()
    assert json.loads((out / "summary.json").read_text())["ticks"] == 1000


def test_candump_log_decodes_with_cantools(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = run_cli(
        "-m", "drive", "demo", "--duration", "0.2", "--lockstep", "--log", "traffic.log", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    log = (out / "traffic.log").read_text()
    assert " T" in log and " R" in log  # sent and received frames are told apart
    import subprocess
    import sys

    from drive.protocol.codec import DEFAULT_DBC

    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DEFAULT_DBC)],
        input=log,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert decoded.count("TorqueCommand(") == 201  # 200 ticks and the final zero torque
    assert "ControlCommand: Enable" in decoded
    assert "ControlCommand: Disable" in decoded


def test_in_process_emulator_bus_reproduces_the_offline_loop_bit_for_bit() -> None:
    codec = Codec()
    overrides = {"duration_s": DURATION, "controller": {"k1": 3.0}, "telemetry_every": 0}
    summary = run_controller(
        None, overrides, {"interface": "emulator", "channel": "default"}, threading.Event()
    )
    assert summary.error is None
    assert summary.ticks == round(DURATION * 1000)
    th1, th2 = offline(load_settings(None, overrides), codec)
    assert (summary.theta1_hat, summary.theta2_hat) == (th1, th2)


def test_the_in_process_emulator_bus_applies_its_filters_to_what_is_queued() -> None:
    # its recv takes queued answers without python-can's loop: the filters must still hold
    codec = Codec()
    enable = codec.control.encode(("Enable", 0))
    heard = {}
    for filters in (None, [{"can_id": codec.status.frame_id, "can_mask": 0x7FF}]):
        bus = can.Bus(interface="emulator", can_filters=filters)
        try:
            bus.send(can.Message(arbitration_id=codec.control.frame_id, data=enable, is_extended_id=False))
            heard[filters is None] = [m.arbitration_id for m in iter(partial(bus.recv, 0.0), None)]
        finally:
            bus.shutdown()
    assert set(heard[True]) == {codec.status.frame_id, codec.feedback.frame_id}  # the drive answers both
    assert heard[False] == [codec.status.frame_id]


def test_in_process_emulator_bus_takes_an_emulator_file_and_its_faults(tmp_path: Path) -> None:
    path = tmp_path / "emulator.yaml"
    path.write_text("plant: coulomb\nfaults: {seed: 3, start_s: 0.5, drop_rate: 0.02}\n")
    summary = run_controller(
        None, {"duration_s": 2.0}, {"interface": "emulator", "channel": str(path)}, threading.Event()
    )
    assert summary.error is None
    assert summary.samples_lost > 10


def test_the_emulated_drive_speaks_the_position_unit_the_dbc_declares(tmp_path: Path) -> None:
    from drive.protocol.codec import DEFAULT_DBC

    dbc = tmp_path / "float_position.dbc"
    dbc.write_text(
        DEFAULT_DBC.read_text().replace(
            'SG_ Position : 16|32@1- (1,0) [-2147483648|2147483647] "counts"',
            'SG_ Position : 16|32@1- (1,0) [-1E+038|1E+038] "rev"',
        )
        + "SIG_VALTYPE_ 258 Position : 1;\n"
    )
    roles = {"position_unit": "revolutions"}
    emulator = tmp_path / "emulator.yaml"
    emulator.write_text(yaml.safe_dump({"dbc": str(dbc), "roles": roles}))
    overrides = {"duration_s": DURATION, "dbc": str(dbc), "roles": roles, "telemetry_every": 0}
    bus = {"interface": "emulator", "channel": str(emulator)}
    revolutions = run_controller(None, overrides, bus, threading.Event())
    counts = run_controller(
        None, {"duration_s": DURATION, "telemetry_every": 0}, {"interface": "emulator"}, threading.Event()
    )
    assert revolutions.error is None and revolutions.ticks == round(DURATION * 1000)
    for key in ("theta1_hat", "theta2_hat"):  # float32 revolutions against 16-bit counts: close
        assert getattr(revolutions, key) == pytest.approx(getattr(counts, key), rel=0.02), key
