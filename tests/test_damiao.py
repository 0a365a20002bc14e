"""Damiao's MIT mode (profile mit, ``firmware: damiao``): its reply's state nibble and
temperatures, its states and clear-error frame; the loop against the emulated Damiao motor,
and Damiao's own driver (damiao-motor, jia-xie/python-damiao-driver) against it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import can
import pytest

from drive.errors import FrameError
from drive.protocol.profiles.mit import CLEAR, ENTER, EXIT, ZERO, MitCodec, MitFirmware, MitProfile
from drive.protocol.profiles.mit_presets import PRESETS
from drive.protocol.states import FaultCode
from drive.settings.controller import DriveSettings
from drive.settings.schema import from_mapping
from tests.conftest import fault_from_before, lockstep_loop, mit_motor

DAMIAO = {"preset": "dm-j4310", "reply_id": 0x11}  # Damiao's master id: commonly the motor id + 0x10
SETTINGS = {"profile": "mit", "node_id": 1, "mit": DAMIAO}
LOCKSTEP = {
    **SETTINGS,
    "clock": "drive",
    "feedback_wait_s": 5.0,
    "controller": {"torque_limit": 8.0, "k1": 7.0},
}


def run(seconds: float, emulator: dict[str, Any] | None = None, **settings: Any) -> Any:
    keys = {"torque_limit": 10.0, **SETTINGS, **(emulator or {})}
    return lockstep_loop(keys, {**LOCKSTEP, **settings}, seconds)


def codec() -> MitCodec:
    return MitCodec(1, PRESETS["dm-j4310"].ranges, 0x11, MitFirmware("damiao", 8, 0))


def test_the_reply_puts_the_state_in_byte_0_and_two_temperatures_in_6_and_7() -> None:
    c = codec()
    data = c.reply(0.5, -2.0, 1.5, temperature=41.0, status=0xA)
    assert data[0] == 0xA1 and (data[6], data[7]) == (41, 41)  # state 0xA, id 1; no offset on Damiao
    r = c.decode_reply(data)
    assert (r.status, r.motor_id, r.temperature, r.rotor_temperature, r.error) == (0xA, 1, 41.0, 41.0, None)
    assert r.position == pytest.approx(0.5, abs=25 / 65535) and r.torque == pytest.approx(1.5, abs=20 / 4095)
    assert c.special(CLEAR) == bytes.fromhex("fffffffffffffffb")
    with pytest.raises(FrameError, match="Damiao_Reply \\(0x011\\): length 6, expected 8"):
        c.decode_reply(data[:6])


def test_the_profile_reads_the_state_from_the_reply() -> None:
    settings = from_mapping(DriveSettings, SETTINGS, "damiao.yaml")
    p = settings.make_profile(1)
    assert isinstance(p, MitProfile) and p.damiao and p.receive_ids() == [0x11]

    def reply(status: int) -> Any:
        data = p.codec.reply(0.1, 0.0, 0.0, status=status)
        return p.handle(can.Message(arbitration_id=0x11, data=data, is_extended_id=False))

    p.startup()
    assert reply(0x0).state.state == "Disabled"  # the enable not taken yet: the state says so
    p.poll()
    assert reply(0x1).state.state == "Enabled"
    p.command(1.0, 1)
    fault = reply(0xC).state
    assert fault.state == "Fault" and fault.fault == "state 0xC (rotor over-temperature)"
    assert p.clear_fault() == [(1, p.codec.special(CLEAR))]
    other = can.Message(arbitration_id=0x11, data=bytes([0x12]) + bytes(7), is_extended_id=False)  # motor 2's
    assert p.handle(other) is None


def test_the_loop_runs_on_the_emulated_damiao_motor() -> None:
    summary = run(1.0)
    assert summary.error is None and summary.ticks == 1000 and summary.invalid_frames == 0


def test_a_damiao_fault_stops_the_run_by_its_state() -> None:
    summary = run(1.0, {"faults": {"start_s": 0.3, "drive_fault": True}})
    assert summary.error == "the drive reports a fault: state 0xA (over-current)"
    assert summary.ticks < 320


def test_a_damiao_can_timeout_is_its_communication_lost_state() -> None:
    """Damiao's CAN timeout disables it with state 0xD, where Katz firmware zeroes silently."""
    lossy = {"watchdog_ms": 1.0, "faults": {"start_s": 0.3, "drop_rate": 0.05, "seed": 3}}
    summary = run(1.0, lossy, clock="local", feedback_wait_s=None)
    assert summary.error == "the drive reports a fault: state 0xD (communication lost (its CAN timeout))"


@pytest.fixture
def motor() -> Iterator[tuple[Any, can.BusABC]]:
    damiao = pytest.importorskip("damiao_motor")
    bus = mit_motor({**DAMIAO, "temperature": 35.0}, torque_limit=10.0)
    try:
        yield damiao.DaMiaoMotor(1, 0x11, bus, motor_type="4310"), bus
    finally:
        bus.shutdown()


def test_damiaos_driver_enables_drives_reads_back_disables_and_clears_the_emulated_motor(
    motor: tuple[Any, can.BusABC],
) -> None:
    dm, bus = motor
    node = bus.nodes[0]  # type: ignore[attr-defined]
    c = codec()
    # its special frames are the protocol's, as ours are
    assert (dm.encode_enable_msg(), dm.encode_disable_msg(), dm.encode_save_position_zero_msg()) == (
        c.special(ENTER),
        c.special(EXIT),
        c.special(ZERO),
    )
    assert dm.encode_clear_error_msg() == c.special(CLEAR)

    def feedback() -> dict[str, Any]:
        msg = bus.recv(0)
        assert msg is not None and msg.arbitration_id == 0x11
        state: dict[str, Any] = dm.decode_sensor_feedback(bytes(msg.data), msg.arbitration_id)
        return state

    dm.enable()
    state = feedback()
    assert node.state == "Enabled" and state["status"] == "ENABLED" and state["can_id"] == 1
    assert (state["t_mos"], state["t_rotor"]) == (35.0, 35.0)
    origin = node.plant.position
    for _ in range(300):  # 0.3 s of samples at 2 N m, kp = kd = 0, built by its encoder
        dm.send_cmd_mit(feedforward_torque=2.0)
        state = feedback()
    assert node.applied == pytest.approx(2.0, abs=20 / 4095)  # its torque code, on our decoder
    moved = node.plant.position - origin
    assert moved > 0.02 and state["pos"] == pytest.approx(node.plant.position, abs=25 / 65535)
    assert state["vel"] == pytest.approx(node.plant.velocity, abs=60 / 4095)
    assert state["torq"] == pytest.approx(2.0, abs=0.06)  # measured: 1 sigma 0.01 of rated
    node.side.fault_code = 0xB  # the motor faults (MOSFET over-temperature)
    node._to_fault(FaultCode.INJECTED)
    dm.send_cmd_mit(feedforward_torque=2.0)  # its driver sees the state before each command
    assert feedback()["status"] == "MOS_OVER_TEMP" and node.applied == 0.0
    dm.clear_error()
    assert feedback()["status"] == "DISABLED" and node.state == "Disabled"
    dm.enable()
    assert feedback()["status"] == "ENABLED"
    dm.disable()
    assert feedback()["status"] == "DISABLED" and node.state == "Disabled"
    assert node.stats.invalid_commands == 0


def test_a_damiao_fault_from_before_is_cleared_by_its_clear_error_frame() -> None:
    fault_from_before(
        lambda: mit_motor(DAMIAO, torque_limit=10.0), LOCKSTEP, r"state 0xA \(over-current\)\): clear it with"
    )
