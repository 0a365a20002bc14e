"""A public MIT-mode driver commands the emulated motor: DFKI's mini-cheetah-motor-driver-
socketcan (``motor_driver.canmotorlib``), which opens a raw SocketCAN socket itself.

Its socket is given a stand-in with the kernel's ``struct can_frame`` layout (16 bytes: id,
length, padding, 8 data bytes), bridged to the in-process emulator bus in lockstep: the
driver packs and unpacks every byte itself, with its own ranges and conversions.  The same
driver runs on vcan0 in the qemu guest where the kernel has one (tests/test_socketcan.py
covers our own stack there)."""

from __future__ import annotations

import struct
import types
from collections.abc import Iterator
from typing import Any

import can
import pytest

from drive.protocol.profiles.mit_presets import PRESETS
from tests.conftest import mit_motor

canmotorlib = pytest.importorskip("motor_driver.canmotorlib")

CAN_EFF_FLAG = 0x80000000
FRAME = struct.Struct("=IB3x8s")  # struct can_frame
# the driver's AK80_9_V1p1 ranges, given to the emulated motor
SILENCE_MS = 40.0  # the emulated motor's silence after set zero (a real one's: about a second)
RANGES = {"p_max": 12.5, "v_max": 22.5, "t_max": 18.0, "kp_max": 500.0, "kd_max": 5.0}


class RawSocket:
    """What the driver uses of ``socket.socket(AF_CAN, SOCK_RAW, CAN_RAW)``, over a python-can bus."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.timeout: float | None = None
        self.sent: list[can.Message] = []

    def setsockopt(self, *args: Any) -> None:
        pass

    def bind(self, address: tuple[str]) -> None:
        pass

    def settimeout(self, timeout: float) -> None:
        self.timeout = timeout

    def send(self, frame: bytes) -> int:
        can_id, dlc, data = FRAME.unpack(frame)
        msg = can.Message(
            arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=bool(can_id & CAN_EFF_FLAG), data=data[:dlc]
        )
        self.sent.append(msg)
        self.bus.send(msg)
        return len(frame)

    def recvfrom(self, size: int) -> tuple[bytes, tuple[str]]:
        msg = self.bus.recv(self.timeout)
        if msg is None:
            raise TimeoutError("timed out")
        can_id = msg.arbitration_id | (CAN_EFF_FLAG if msg.is_extended_id else 0)
        frame = FRAME.pack(can_id, msg.dlc, bytes(msg.data).ljust(8, b"\0"))
        return frame[:size], ("can0",)  # a datagram read into a shorter buffer is cut, as the kernel does


# each motor type of DFKI's driver, as our preset of its firmware
DFKI_TYPES = {
    "AK80_6_V1": "ak80-6-v1",
    "AK80_6_V1p1": "ak80-6-v1.1",
    "AK80_6_V2": "ak80-6-v2",
    "AK80_9_V1p1": "ak80-9-v1.1",
    "AK80_9_V2": "ak80-9-v2",
    "AK70_10_V1p1": "ak70-10-v1.1",
    "AK10_9_V1p1": "ak10-9-v1.1",
}


def test_the_presets_of_dfkis_firmware_are_its_drivers_own_ranges() -> None:
    for motor_type, name in DFKI_TYPES.items():
        ctrl = canmotorlib.CanMotorController.__new__(canmotorlib.CanMotorController)
        params = {
            "AK80_6_V1": canmotorlib.AK80_6_V1_PARAMS,
            "AK80_6_V1p1": canmotorlib.AK80_6_V1p1_PARAMS,
            "AK80_6_V2": canmotorlib.AK80_6_V2_PARAMS,
            "AK80_9_V1p1": canmotorlib.AK80_9_V1p1_PARAMS,
            "AK80_9_V2": canmotorlib.AK80_9_V2_PARAMS,
            "AK70_10_V1p1": canmotorlib.AK70_10_V1p1_params,
            "AK10_9_V1p1": canmotorlib.AK10_9_V1p1_PARAMS,
        }[motor_type]
        assert ctrl is not None and motor_type in canmotorlib.legitimate_motors
        r = PRESETS[name].ranges
        assert (r.p_max, r.v_max, r.t_max, r.kp_max, r.kd_max) == (
            params["P_MAX"],
            params["V_MAX"],
            params["T_MAX"],
            params["KP_MAX"],
            params["KD_MAX"],
        ), motor_type
        assert (params["P_MIN"], params["V_MIN"], params["T_MIN"]) == (-r.p_max, -r.v_max, -r.t_max)


@pytest.fixture(params=["AK80_9_V1p1"])
def motor(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Any, RawSocket]]:
    bus = mit_motor({"preset": DFKI_TYPES[request.param], "zero_silence_ms": SILENCE_MS}, torque_limit=18.0)
    raw = RawSocket(bus)
    real = canmotorlib.socket
    fake = types.SimpleNamespace(
        socket=lambda *args: raw,
        AF_CAN=real.AF_CAN,
        SOCK_RAW=real.SOCK_RAW,
        CAN_RAW=real.CAN_RAW,
        SOL_CAN_RAW=real.SOL_CAN_RAW,
        CAN_RAW_LOOPBACK=real.CAN_RAW_LOOPBACK,
    )
    monkeypatch.setattr(canmotorlib, "socket", fake)
    # its wait for a real motor's flash write (1.5 s for ~1 s), scaled as the motor's silence is
    monkeypatch.setattr(canmotorlib, "set_zero_sleep", 1.5 * SILENCE_MS * 1e-3)
    monkeypatch.setattr(canmotorlib.CanMotorController, "can_socket_declared", False)
    try:
        yield bus, raw
    finally:
        bus.shutdown()


@pytest.mark.parametrize("motor", list(DFKI_TYPES), indirect=True)
def test_dfki_driver_enters_zeroes_drives_reads_back_and_exits(motor: tuple[Any, RawSocket]) -> None:
    """Each motor type the driver speaks, against the emulated motor set up as that firmware."""
    bus, raw = motor
    node = bus.nodes[0]
    motor_type = next(t for t, name in DFKI_TYPES.items() if name == node.settings.mit.preset)
    r = PRESETS[node.settings.mit.preset].ranges
    p_step, v_step, t_step = 2 * r.p_max / 65535, 2 * r.v_max / 4095, 2 * r.t_max / 4095
    ctrl = canmotorlib.CanMotorController("can0", motor_id=1, motor_type=motor_type)
    sign = ctrl.motorParams["AXIS_DIRECTION"]  # the driver's own frame: -1 on some firmware, both ways
    pos, vel, _ = ctrl.enable_motor()  # set zero, then enter motor mode
    assert node.state == "Enabled"
    assert [bytes(m.data).hex() for m in raw.sent] == ["fffffffffffffffe", "fffffffffffffffc"]
    assert abs(pos) <= p_step  # zero set where it stood
    assert vel == pytest.approx(sign * node.plant.velocity, abs=v_step)  # the emulator's initial speed
    origin = node.plant.position
    for _ in range(400):  # 0.4 s of the motor's samples at 2 N m on the motor, kp = kd = 0
        pos, vel, torque = ctrl.send_rad_command(0.0, 0.0, 0.0, 0.0, 2.0 * sign)
    moved = node.plant.position - origin
    assert moved > 0.02  # it turned the way the torque pushes
    # what the driver reads back is where the motor is, to the reply's 16-bit code
    assert pos == pytest.approx(sign * moved, abs=p_step)
    assert vel == pytest.approx(sign * node.plant.velocity, abs=v_step)
    assert torque == pytest.approx(sign * node.applied, abs=t_step + 0.05)  # measured: noise 0.01 of rated
    assert node.applied == pytest.approx(2.0, abs=t_step)  # its t_ff, decoded with its own ranges
    ctrl.disable_motor()  # a zero command, then exit motor mode
    assert node.state == "Disabled" and node.applied == 0.0
    assert bytes(raw.sent[-1].data).hex() == "fffffffffffffffd"
    assert node.stats.invalid_commands == 0 and node.side.gains_refused == 0


def test_dfki_driver_without_its_wait_after_set_zero_loses_its_enter_frame(
    motor: tuple[Any, RawSocket], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The driver waits after set zero because the motor is silent while it writes flash:
    without the wait, its enter frame falls in the silence, as on a real motor."""
    bus, _ = motor
    monkeypatch.setattr(canmotorlib, "set_zero_sleep", 0.0)
    ctrl = canmotorlib.CanMotorController("can0", motor_id=1, motor_type="AK80_9_V1p1")
    assert ctrl.enable_motor() is None  # it prints its error and returns nothing
    assert bus.nodes[0].state == "Disabled" and bus.nodes[0].side.zeros == 1
