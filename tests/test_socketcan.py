"""SocketCAN as users meet it, on a kernel CAN bus: ``vcan0``.

These run where vcan0 exists: inside the qemu guest that ``scripts/vcan_guest.py`` boots
(CI does), or on a Linux machine after ``modprobe vcan; ip link add dev vcan0 type vcan;
ip link set up vcan0``.  Elsewhere they are skipped, except where FRICTION_DRIVE_VCAN is
``required`` (the guest sets it): there a missing vcan0 fails them.  Python runs some 50x
slower in the guest, so nothing here measures time; runs are short.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from drive.base.bus import open_bus, socketcan_config
from drive.protocol import buserrors
from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from drive.runtime.port import BusFault, ForeignSender, Port
from drive.runtime.run import make_axes, own_ids
from drive.settings.controller import load_settings
from drive.settings.emulator import EmulatorSettings, MitMotor
from emulator.drives.node import DriveNode
from tests.conftest import EMULATED_MOTOR
from tests.test_hil import offline

pytestmark = pytest.mark.vcan
CHANNEL = "vcan0"
CODEC = Codec()


@pytest.fixture(autouse=True)
def vcan0() -> None:
    if not Path("/sys/class/net", CHANNEL).exists():
        message = f"no {CHANNEL} here: python -m scripts.vcan_guest -- python -m pytest -m vcan"
        if os.environ.get("FRICTION_DRIVE_VCAN") == "required":
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture
def other_node() -> Iterator[can.BusABC]:
    """Another node on vcan0: sees everything, sends what a test makes it send."""
    bus = can.Bus(interface="socketcan", channel=CHANNEL)
    yield bus
    bus.shutdown()


def controller_port() -> tuple[Port, can.BusABC]:
    """The controller's port on vcan0, configured as ``drive run`` configures it."""
    settings = load_settings(None)
    axes = make_axes(settings)
    watched = own_ids(settings, axes, CODEC.telemetry)
    bus = open_bus(socketcan_config({"interface": "socketcan", "channel": CHANNEL}, axes, watched))
    return Port(bus, None, CODEC.message_name, watched), bus


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True)


def test_kernel_filters_keep_other_ids_out_and_own_frames_are_not_echoed(other_node: can.BusABC) -> None:
    port, bus = controller_port()
    try:
        for k in range(500):  # a busy bus of other nodes
            other_node.send(can.Message(arbitration_id=0x300 + k % 200, data=b"\0" * 8, is_extended_id=False))
        other_node.send(
            can.Message(arbitration_id=CODEC.feedback.frame_id, data=b"\1" * 8, is_extended_id=False)
        )
        port.send(CODEC.command.frame_id, bytes(8))  # ours: the kernel does not hand it back
        got = []
        while (msg := bus.recv(1.0)) is not None:
            got.append(msg)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(CODEC.feedback.frame_id, b"\1" * 8)]
        seen = other_node.recv(1.0)
        while seen is not None and seen.arbitration_id != CODEC.command.frame_id:
            seen = other_node.recv(1.0)
        assert seen is not None  # the other node saw the command on the bus
    finally:
        bus.shutdown()


@pytest.mark.parametrize("arb", [CODEC.command.frame_id, CODEC.control.frame_id])
def test_a_frame_on_an_id_the_controller_sends_is_another_sender(other_node: can.BusABC, arb: int) -> None:
    port, bus = controller_port()
    try:
        other_node.send(can.Message(arbitration_id=arb, data=bytes(8), is_extended_id=False))
        with pytest.raises(ForeignSender, match=f"0x{arb:03X}.*another sender"):
            while port.recv(2.0) is not None:
                pass
    finally:
        bus.shutdown()


def test_arrival_is_the_kernels_receive_timestamp(other_node: can.BusABC) -> None:
    port, bus = controller_port()
    try:
        other_node.send(
            can.Message(arbitration_id=CODEC.feedback.frame_id, data=bytes(8), is_extended_id=False)
        )
        after_send = time.perf_counter_ns()
        time.sleep(0.05)  # the process is busy elsewhere: the frame waits in the socket
        before_read = time.perf_counter_ns()
        assert port.recv(2.0) is not None
        assert port.t_rx <= after_send < before_read  # when it arrived, not when it was read
        assert port.counts.untrusted_timestamps == 0
    finally:
        bus.shutdown()


def test_error_frames_are_counted_and_bus_off_stops(other_node: can.BusABC) -> None:
    port, bus = controller_port()
    try:
        other_node.send(buserrors.error_frame(buserrors.CAN_ERR_CRTL, buserrors.CRTL_TX_WARNING))
        other_node.send(buserrors.error_frame(buserrors.CAN_ERR_ACK))
        other_node.send(buserrors.error_frame(buserrors.CAN_ERR_BUSOFF))
        assert port.recv(2.0) is not None
        assert port.recv(2.0) is not None
        with pytest.raises(BusFault, match="bus-off"):
            port.recv(2.0)
        assert port.counts.error_frames == 3
        assert port.counts.bus_errors == {"error-warning": 1, "no-ack": 1, "bus-off": 1}
    finally:
        bus.shutdown()


def test_error_passive_stops(other_node: can.BusABC) -> None:
    port, bus = controller_port()
    try:
        other_node.send(buserrors.error_frame(buserrors.CAN_ERR_CRTL, buserrors.CRTL_RX_PASSIVE))
        with pytest.raises(BusFault, match="error-passive"):
            port.recv(2.0)
    finally:
        bus.shutdown()


def test_sends_refused_by_the_kernel_are_retried_then_stop_naming_the_error() -> None:
    port, bus = controller_port()
    port.retry_wait_s = 0.0
    ip("link", "set", CHANNEL, "down")
    try:
        for _ in range(port.max_send_failures - 1):
            port.send(CODEC.command.frame_id, bytes(8))  # refused, retried, given up, counted
        with pytest.raises(BusFault, match=r"sending failed for 10 frames in a row.*Network is down"):
            port.send(CODEC.command.frame_id, bytes(8))
        assert port.counts.send_failures == port.max_send_failures
        assert port.counts.send_retries == port.max_send_failures * (port.send_tries - 1)
    finally:
        ip("link", "set", CHANNEL, "up")
        bus.shutdown()


def test_lockstep_on_vcan0_equals_the_offline_loop() -> None:
    node_bus = can.Bus(interface="socketcan", channel=CHANNEL)
    node = DriveNode(EmulatorSettings(mode="lockstep"), node_bus, CODEC)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    overrides: dict[str, Any] = {
        "duration_s": 0.5,
        "controller": {"k1": 3.0, **EMULATED_MOTOR},  # a kernel bus: the motor's figures stated
        "feedback_wait_s": 30.0,
    }
    try:
        summary = run_controller(
            None, overrides, {"interface": "socketcan", "channel": CHANNEL}, threading.Event()
        )
    finally:
        node.stop.set()
        thread.join(timeout=30)
        node_bus.shutdown()
    assert summary.error is None, summary.error
    assert summary.ticks == 500
    th1, th2 = offline(load_settings(None, overrides), CODEC)
    assert (summary.theta1_hat, summary.theta2_hat) == (th1, th2)  # to the last bit


def test_both_programs_on_vcan0_from_the_command_line(tmp_path: Path) -> None:
    """``emulator run`` and ``drive run`` as users start them, in lockstep over the kernel bus,
    and bad channels said in one line each."""
    emulator = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "-i", "socketcan", "-c", CHANNEL, "--mode", "lockstep"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    ip("link", "add", "dev", "vcan4", "type", "vcan")  # down
    try:
        assert emulator.stdout is not None
        assert emulator.stdout.readline().startswith("emulator: lugre plant, lockstep")
        config = tmp_path / "controller.yaml"
        config.write_text(
            yaml.safe_dump({"feedback_wait_s": 30.0, "controller": {"k1": 3.0, **EMULATED_MOTOR}})
        )
        run = [sys.executable, "-m", "drive", "run", "--config", str(config), "--json"]
        procs = {
            "run": subprocess.Popen([*run, "-i", "socketcan", "-c", CHANNEL, "--duration", "0.3"], **PIPES),
            "absent": subprocess.Popen([*run, "-i", "socketcan", "-c", "vcan9"], **PIPES),
            "down": subprocess.Popen([*run, "-i", "socketcan", "-c", "vcan4"], **PIPES),
        }
        done = {name: p.communicate(timeout=240) for name, p in procs.items()}
    finally:
        emulator.terminate()
        emulator.communicate(timeout=60)
        ip("link", "delete", "vcan4")
    summary = json.loads(done["run"][0].strip().splitlines()[-1])
    assert procs["run"].returncode == 0, done["run"][1]
    assert summary["ticks"] == 300 and summary["error"] is None
    assert procs["absent"].returncode == 2
    assert (
        done["absent"][1]
        .strip()
        .startswith("drive: error: CAN bus (interface socketcan, channel vcan9): no network interface vcan9")
    )
    assert procs["down"].returncode == 2
    assert done["down"][1].strip() == (
        "drive: error: CAN bus (interface socketcan, channel vcan4): vcan4 is down "
        "(ip link set vcan4 up type can bitrate ...)"
    )


PIPES: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}


def test_the_emulator_plays_two_kernel_buses_and_a_controller_runs_on_each(tmp_path: Path) -> None:
    """``emulator run`` with ``buses:`` on vcan1 and vcan2, a process per bus, in lockstep;
    a ``drive run`` on each bus reaches its duration, and neither hears the other's drive."""
    for n in (1, 2):
        if not Path("/sys/class/net", f"vcan{n}").exists():
            pytest.fail(f"no vcan{n}: scripts/vcan_guest.py brings up vcan0 to vcan3")
    buses = tmp_path / "buses.yaml"
    buses.write_text(
        yaml.safe_dump(
            {
                "mode": "lockstep",
                "buses": [{"bus": {"interface": "socketcan", "channel": f"vcan{n}"}} for n in (1, 2)],
            }
        )
    )
    emulator = subprocess.Popen([sys.executable, "-m", "emulator", "run", "--config", str(buses)], **PIPES)
    try:
        assert emulator.stdout is not None
        said = [emulator.stdout.readline(), emulator.stdout.readline()]
        assert all(s.startswith("emulator: bus ") and "lockstep" in s for s in said), said
        config = tmp_path / "controller.yaml"
        config.write_text(
            yaml.safe_dump({"feedback_wait_s": 30.0, "controller": {"k1": 3.0, **EMULATED_MOTOR}})
        )
        run = [sys.executable, "-m", "drive", "run", "--config", str(config), "--json", "--duration", "0.2"]
        procs = [subprocess.Popen([*run, "-i", "socketcan", "-c", f"vcan{n}"], **PIPES) for n in (1, 2)]
        done = [p.communicate(timeout=240) for p in procs]
    finally:
        emulator.terminate()
        out, _ = emulator.communicate(timeout=60)
    for p, (stdout, stderr) in zip(procs, done, strict=True):
        assert p.returncode == 0, stderr
        summary = json.loads(stdout.strip().splitlines()[-1])
        assert summary["ticks"] == 200 and summary["error"] is None
    report = json.loads(out.strip().splitlines()[-1].removeprefix("emulator: "))
    assert [b["index"] for b in report["buses"]] == [0, 1]
    assert [b["commands"] for b in report["buses"]] == [201, 201], report  # each its own controller's


def test_one_controller_runs_three_kernel_buses_from_one_loop(tmp_path: Path) -> None:
    """``emulator run`` with a drive on each of vcan1 to vcan3 (a process per bus, lockstep),
    and one ``drive run`` over the three (``buses:``): one select over the three sockets,
    every tick answering each bus's axis, each frame logged on its bus's channel."""
    channels = [f"vcan{n}" for n in (1, 2, 3)]
    for name in channels:
        if not Path("/sys/class/net", name).exists():
            pytest.fail(f"no {name}: scripts/vcan_guest.py brings up vcan0 to vcan3")
    buses = tmp_path / "buses.yaml"
    socketcan = [{"bus": {"interface": "socketcan", "channel": c}} for c in channels]
    buses.write_text(yaml.safe_dump({"mode": "lockstep", "buses": socketcan}))
    emulator = subprocess.Popen([sys.executable, "-m", "emulator", "run", "--config", str(buses)], **PIPES)
    log = tmp_path / "run.blf"
    try:
        assert emulator.stdout is not None
        said = [emulator.stdout.readline() for _ in channels]
        assert all(s.startswith("emulator: bus ") and "lockstep" in s for s in said), said
        config = tmp_path / "controller.yaml"
        stated = {"k1": 3.0, **EMULATED_MOTOR}
        controller = {
            "feedback_wait_s": 30.0,
            "duration_s": 0.2,
            "controller": stated,
            "log": {"file": str(log)},
            "buses": [{"name": f"leg{i}", **b} for i, b in enumerate(socketcan)],
        }
        config.write_text(yaml.safe_dump(controller))
        run = subprocess.run(
            [sys.executable, "-m", "drive", "run", "--config", str(config), "--json"], timeout=240, **PIPES
        )
    finally:
        emulator.terminate()
        out, _ = emulator.communicate(timeout=60)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["ticks"] == 200 and summary["error"] is None
    assert sorted(summary["axes"]) == ["leg0.node0", "leg1.node0", "leg2.node0"]
    report = json.loads(out.strip().splitlines()[-1].removeprefix("emulator: "))
    assert [b["commands"] for b in report["buses"]] == [201, 201, 201], report
    with can.LogReader(str(log)) as reader:
        channels_logged = {int(msg.channel) for msg in reader}
    assert channels_logged == {0, 1, 2}


def test_a_moteus_over_can_fd_on_vcan0_in_lockstep() -> None:
    """The moteus profile on the kernel's CAN FD bus: 29-bit commands and 11-bit replies,
    every frame FD with BRS, through the kernel filters its ids make; the emulated moteus
    on its own FD socket."""
    pytest.importorskip("moteus")
    if int(Path("/sys/class/net", CHANNEL, "mtu").read_text()) != 72:
        pytest.skip(f"{CHANNEL} is not at the CAN FD MTU: ip link set {CHANNEL} mtu 72")
    node_bus = can.Bus(interface="socketcan", channel=CHANNEL, fd=True)
    node = DriveNode(EmulatorSettings(mode="lockstep", profile="moteus", node_id=1), node_bus, CODEC)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    seen = can.Bus(interface="socketcan", channel=CHANNEL, fd=True)
    overrides: dict[str, Any] = {
        "profile": "moteus",
        "node_id": 1,
        "clock": "drive",
        "duration_s": 0.2,
        "controller": {"k1": 3.0, **EMULATED_MOTOR},
        "feedback_wait_s": 30.0,
    }
    try:
        summary = run_controller(
            None, overrides, {"interface": "socketcan", "channel": CHANNEL, "fd": True}, threading.Event()
        )
        frames = []
        while (msg := seen.recv(0.5)) is not None:
            frames.append(msg)
    finally:
        node.stop.set()
        thread.join(timeout=30)
        node_bus.shutdown()
        seen.shutdown()
    assert summary.error is None, summary.error
    assert summary.ticks == 200 and summary.invalid_frames == 0
    assert {(m.arbitration_id, m.is_extended_id) for m in frames} == {(0x8001, True), (0x100, False)}
    assert all(m.is_fd and m.bitrate_switch for m in frames)


def test_dfki_driver_commands_the_emulated_mit_motor_on_its_own_raw_socket() -> None:
    """DFKI's mini-cheetah driver opens a CAN_RAW socket itself, with the local loopback off
    as for a real bus, so it speaks over a vxcan pair (a kernel tunnel: what one end sends,
    the other receives): enter, zero, torque, the position read back, exit, against the
    emulated motor with the driver's own ranges."""
    canmotorlib = pytest.importorskip("motor_driver.canmotorlib")
    try:
        ip("link", "add", "dev", "vxcan0", "type", "vxcan", "peer", "name", "vxcan1")
    except subprocess.CalledProcessError:
        pytest.skip("no vxcan here (modprobe vxcan)")
    ip("link", "set", "up", "vxcan0")
    ip("link", "set", "up", "vxcan1")
    # the driver's AK80_9_V1p1 figures; its silence after set zero short, as the driver's wait
    ranges = MitMotor(preset="ak80-9-v1.1", zero_silence_ms=40.0)
    settings = EmulatorSettings(mode="lockstep", profile="mit", node_id=1, torque_limit=18.0, mit=ranges)
    node_bus = can.Bus(interface="socketcan", channel="vxcan1")
    node = DriveNode(settings, node_bus, CODEC)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    canmotorlib.set_zero_sleep = 0.06  # its wait for a real motor's flash write (1.5 s), scaled likewise
    canmotorlib.CanMotorController.can_socket_declared = False
    try:
        motor = canmotorlib.CanMotorController(
            "vxcan0", motor_id=1, motor_type="AK80_9_V1p1", socket_timeout=30
        )
        pos, _, _ = motor.enable_motor()
        assert abs(pos) <= 25 / 65535 and node.state == "Enabled"
        origin = node.plant.position
        for _ in range(100):
            pos, _, torque = motor.send_rad_command(0.0, 0.0, 0.0, 0.0, 2.0)
        assert pos == pytest.approx(node.plant.position - origin, abs=25 / 65535) and pos > 0.0
        assert torque == pytest.approx(2.0, abs=36 / 4095)
        motor.disable_motor()
        assert node.state == "Disabled" and node.stats.invalid_commands == 0
    finally:
        if canmotorlib.CanMotorController.motor_socket is not None:
            canmotorlib.CanMotorController.motor_socket.close()
        canmotorlib.CanMotorController.can_socket_declared = False
        node.stop.set()
        thread.join(timeout=30)
        node_bus.shutdown()
        ip("link", "delete", "vxcan0")
