"""ODrive CAN Simple profile: DBC, golden bytes, end to end against the emulator; bus load."""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from drive.errors import ConfigError, FrameError
from drive.protocol import busload
from drive.protocol.codec import Codec
from drive.protocol.profile import Position, State
from drive.protocol.profiles.odrive import ODRIVE_DBC, ODriveDatabase, ODriveProfile, odrive_dbc
from drive.protocol.states import DriveState, FaultCode
from drive.runtime.stats import RunSummary
from drive.settings.emulator import EmulatorSettings, ODriveQuirks
from emulator.drives.node import DriveNode
from emulator.drives.odrive import ODriveSide
from tests.conftest import run_against_nodes, run_cli

NODE = 3


def test_dbc_loads_strictly_with_can_simple_ids() -> None:
    db = cantools.database.load_file(str(ODRIVE_DBC), strict=True)
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {
        "Heartbeat": 0x01,
        "Estop": 0x02,
        "Set_Axis_State": 0x07,
        "Get_Encoder_Estimates": 0x09,
        "Set_Controller_Mode": 0x0B,
        "Set_Input_Torque": 0x0E,
        "Clear_Errors": 0x18,
        "Get_Torques": 0x1C,
    }
    profile = ODriveProfile(NODE)
    assert profile.db.ids["Set_Input_Torque"] == (NODE << 5) | 0x0E == 0x6E


def test_golden_bytes() -> None:
    p = ODriveProfile(NODE)  # 0.6: 8-byte frames, as ODrive's definitions of the line say
    assert p.command(1.5) == [(0x6E, struct.pack("<fI", 1.5, 0))]
    start = p.startup()
    assert start == [  # no Clear_Errors: a fault from before is cleared only when asked
        (0x6B, struct.pack("<II", 1, 1)),  # Set_Controller_Mode: TORQUE_CONTROL, PASSTHROUGH
        (0x6E, struct.pack("<fI", 0.0, 0)),  # zero torque before closing the loop
        (0x67, struct.pack("<II", 8, 0)),  # Set_Axis_State: CLOSED_LOOP_CONTROL
    ]
    assert p.feeding() == [(0x6E, struct.pack("<fI", 0.0, 0))]  # each period, until closed loop
    assert p.clear_fault() == [(0x78, b"\x00")]  # Clear_Errors, Identify 0 (1 blinks the LED)
    assert ODriveProfile(NODE, odrive_dbc("0.5.6")).clear_fault() == [(0x78, b"")]
    # then IDLE
    assert p.shutdown() == [(0x6E, struct.pack("<fI", 0.0, 0)), (0x67, struct.pack("<II", 1, 0))]


def test_events() -> None:
    p = ODriveProfile(NODE)
    enc = can.Message(arbitration_id=0x69, data=struct.pack("<ff", 0.25, 1.0), is_extended_id=False)
    event = p.handle(enc)
    assert isinstance(event, Position) and event.value == pytest.approx(0.25 * 2 * 3.141592653589793)
    beat = can.Message(arbitration_id=0x61, data=struct.pack("<IBBBB", 0, 8, 0, 0, 0), is_extended_id=False)
    assert p.handle(beat) == State("Enabled")
    torques = can.Message(arbitration_id=0x7C, data=struct.pack("<ff", 0.5, 0.4), is_extended_id=False)
    assert p.handle(torques) == State("Enabled", applied_torque=0.5)  # the setpoint the drive used
    idle = can.Message(arbitration_id=0x61, data=struct.pack("<IBBBB", 0, 1, 0, 0, 0), is_extended_id=False)
    assert p.handle(idle) == State("Disabled", detail="axis state IDLE")
    failed = can.Message(
        arbitration_id=0x61, data=struct.pack("<IBBBB", 0, 1, 14, 0, 0), is_extended_id=False
    )
    assert p.handle(failed) == State("Disabled", detail="axis state IDLE, procedure result NOT_CALIBRATED")
    fault = can.Message(
        arbitration_id=0x61, data=struct.pack("<IBBBB", 0x01000100, 1, 0, 0, 0), is_extended_id=False
    )
    assert p.handle(fault) == State(
        "Fault", "axis error 0x1000100 (DC_BUS_OVER_VOLTAGE | WATCHDOG_TIMER_EXPIRED)"
    )
    old = ODriveProfile(NODE, odrive_dbc("0.5.6"))
    assert old.handle(fault) == State("Fault", "axis error 0x1000100 (ENCODER_FAILED | bit 24)")
    assert old.handle(torques) is None  # 0.5.6 has no Get_Torques: cmd 0x1C is Get_ADC_Voltage
    other_node = can.Message(arbitration_id=0x29, data=bytes(8), is_extended_id=False)
    assert p.handle(other_node) is None
    assert p.quantize(0.1) == struct.unpack("<f", struct.pack("<f", 0.1))[0]


def run_odrive(make_bus: Callable[[str], can.BusABC], channel: str) -> tuple[RunSummary, str]:
    summary, (node,) = run_against_nodes(
        make_bus,
        channel,
        [EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE)],
        {"profile": "odrive", "node_id": NODE, "duration_s": 2.0, "controller": {"k1": 3.0}},
    )
    return summary, node.state


def test_end_to_end_in_lockstep(virtual_buses: Callable[[str], can.BusABC]) -> None:
    sniffer = virtual_buses("odrive-e2e")
    summary, node_state = run_odrive(virtual_buses, "odrive-e2e")
    assert summary.error is None
    assert summary.ticks == 2000
    assert node_state == "Disabled"
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    assert {m.arbitration_id >> 5 for m in frames} == {NODE}
    sent = [m for m in frames if m.arbitration_id in (0x78, 0x6B, 0x6E, 0x67)]
    assert [m.arbitration_id for m in sent[:3]] == [0x6B, 0x6E, 0x67]
    assert 0x78 not in {m.arbitration_id for m in sent}  # a drive with no fault is not cleared
    assert (sent[-2].arbitration_id, sent[-1].arbitration_id) == (0x6E, 0x67)
    assert struct.unpack_from("<f", sent[-2].data)[0] == 0.0
    assert struct.unpack_from("<I", sent[-1].data)[0] == 1  # IDLE


def test_odrive_and_builtin_lockstep_runs_agree(virtual_buses: Callable[[str], can.BusABC]) -> None:
    # same plant and scenario; only the protocol's quantisation differs (float32 rev and N m)
    odrive, _ = run_odrive(virtual_buses, "odrive-cmp")
    builtin, _ = run_against_nodes(
        virtual_buses,
        "builtin-cmp",
        [EmulatorSettings(mode="lockstep")],
        {"duration_s": 2.0, "controller": {"k1": 3.0}},
    )
    for key in ("theta1_hat", "theta2_hat"):
        assert getattr(odrive, key) == pytest.approx(getattr(builtin, key), rel=0.02), key


def test_emulated_odrive_watchdog_faults_and_reports_axis_error(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    bus = virtual_buses("odrive-wd")
    node = DriveNode(
        EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE, watchdog_ms=3.0),
        virtual_buses("odrive-wd-node"),
        Codec(),
    )
    profile = ODriveProfile(NODE)
    for arb, data in profile.startup():
        node.handle(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    assert node.state == "Enabled"
    # the watchdog counts drive samples: 3 ms at 1 kHz is 3 samples without a command
    for _ in range(3):
        node.advance()
    assert node.state == "Enabled"
    node.advance()
    assert node.state == "Fault" and node.fault == "Watchdog"
    (arb, data), _torques = node.side.status(node.state, node.fault, node.applied, -1)  # all frames
    assert profile.handle(can.Message(arbitration_id=arb, data=data, is_extended_id=False)) == State(
        "Fault", "axis error 0x1000000 (WATCHDOG_TIMER_EXPIRED)"
    )
    del bus


def test_bus_load_figures_and_warning() -> None:
    assert busload.frame_bits(8) == (111, 135)
    assert busload.frame_bits(0) == (47, 55)
    profile = ODriveProfile(0)
    share = busload.load(profile.frames_per_tick(0), 1000.0, 1, 500_000)
    # Set_Input_Torque and Get_Encoder_Estimates each ms, Get_Torques per 10 ms, a heartbeat per 100 ms
    expected = busload.frame_bits(8)[1] * (2 + 1 / 10 + 1 / 100) * 1000
    assert share == pytest.approx(expected / 500_000)
    assert busload.warning(share, 1000.0, 1, 500_000) is None
    text = busload.warning(busload.load(profile.frames_per_tick(0), 4000.0, 2, 500_000), 4000.0, 2, 500_000)
    assert text is not None and "the bus cannot carry it" in text and "2 axes at 4000 Hz" in text


def test_drive_run_warns_about_bus_load() -> None:
    proc = run_cli(
        "-m",
        "drive",
        "run",
        "-i",
        "virtual",
        "-c",
        "nobody",
        "-b",
        "125000",
        "--duration",
        "0.1",
    )
    assert "drive: warning: bus load" in proc.stderr
    assert "on 125 kbit/s: the bus cannot carry it" in proc.stderr


OFFICIAL_056 = Path(__file__).parent / "data" / "odrive-cansimple-fw-v0.5.6.dbc"


def test_the_0_5_6_dbc_encodes_and_decodes_as_the_official_one() -> None:
    from drive.protocol.profiles.odrive import odrive_dbc

    official = cantools.database.load_file(str(OFFICIAL_056), strict=False)
    ours = cantools.database.load_file(str(odrive_dbc("0.5.6")), strict=True)
    theirs = {m.frame_id: m for m in official.messages if m.frame_id < 0x20}
    shared = [m for m in ours.messages if m.frame_id in theirs]
    assert {m.name for m in shared} == {
        "Heartbeat",
        "Set_Axis_State",
        "Get_Encoder_Estimates",
        "Set_Controller_Mode",
        "Set_Input_Torque",
        "Clear_Errors",
    }
    for m in shared:
        o = theirs[m.frame_id]
        assert m.length == o.length, m.name
        values = {s.name: (1.5 if s.is_float else (1 if s.length == 1 else 8)) for s in m.signals}
        data = m.encode(values, strict=False)
        assert data == o.encode(values, strict=False), m.name  # same bytes, length included
        assert o.decode(data, decode_choices=False) == m.decode(data, decode_choices=False), m.name
    heartbeat = next(m for m in shared if m.name == "Heartbeat")
    official_errors = theirs[heartbeat.frame_id].get_signal_by_name("Axis_Error").choices
    assert {int(k): str(v) for k, v in heartbeat.get_signal_by_name("Axis_Error").choices.items()} == {
        int(k): str(v) for k, v in official_errors.items()
    }


def test_the_emulated_odrive_takes_official_8_byte_and_4_byte_frames() -> None:

    side = ODriveSide(EmulatorSettings(profile="odrive", node_id=NODE, encoder_bits=16, firmware="0.5.6"))
    official = cantools.database.load_file(str(OFFICIAL_056), strict=False)
    mode = official.get_message_by_name("Axis0_Set_Controller_Mode")
    state = official.get_message_by_name("Axis0_Set_Axis_State")
    torque = official.get_message_by_name("Axis0_Set_Input_Torque")

    def frame(cmd: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=NODE << 5 | cmd, data=data, is_extended_id=False)

    side.action(frame(0x0B, mode.encode({"Control_Mode": 1, "Input_Mode": 1})), 0)
    assert side.action(frame(0x07, state.encode({"Axis_Requested_State": 8})), 0)[0] == "Enable"
    assert side.action(frame(0x0E, torque.encode({"Input_Torque": 0.25})), 0) == ("torque", 0.25, None)
    # ODrive's own host code packs only the 4 bytes the firmware reads
    assert side.action(frame(0x0E, struct.pack("<f", -0.5)), 0) == ("torque", -0.5, None)
    assert side.action(frame(0x07, struct.pack("<I", 1)), 0)[0] == "Disable"
    with pytest.raises(FrameError, match="length 2, expected at least 4"):
        side.action(frame(0x0E, b"\x00\x00"), 0)


HEADER_06 = Path(__file__).parent / "data" / "ros_odrive-can_simple_messages.hpp"
ENUMS_06 = Path(__file__).parent / "data" / "ros_odrive-odrive_enums.h"
ENUMS_056 = Path(__file__).parent / "data" / "odrive-enums-fw-v0.5.6.py"
SIGNAL = re.compile(
    r"can_set_signal_raw<(\w+)>\(buf, (\w+), (\d+), (\d+), true(?:, ([\d.e-]+)f, ([\d.e-]+)f)?\)"
)


def official_06_messages() -> dict[str, tuple[int, int, list[tuple[str, str, int, int, float]]]]:
    """ODrive's own message definitions of the 0.6 line: name -> (cmd id, length, signals)."""
    out = {}
    for block in HEADER_06.read_text().split("struct ")[1:]:
        name = block.split("_msg_t", 1)[0]
        cmd = int(re.search(r"cmd_id = (0x[0-9A-Fa-f]+);", block).group(1), 16)  # type: ignore[union-attr]
        length = int(re.search(r"msg_length = (\d+);", block).group(1))  # type: ignore[union-attr]
        encode = block.split("void decode_buf", 1)[0]
        signals = [
            (ctype, sig, int(start), int(bits), float(scale or 1.0))
            for ctype, sig, start, bits, scale, _ in SIGNAL.findall(encode)
        ]
        out[name] = (cmd, length, signals)
    return out


def official_06_enum(enum: str, prefix: str) -> dict[int, str]:
    text = ENUMS_06.read_text()
    body = text[text.index(f"enum {enum} {{") :].split("};", 1)[0]
    return {int(v, 0): n for n, v in re.findall(prefix + r"(\w+)\s*=\s*(0x[0-9A-Fa-f]+|\d+)", body)}


def choices(db: Any, message: str, signal: str) -> dict[int, str]:
    return {
        int(k): str(v) for k, v in db.get_message_by_name(message).get_signal_by_name(signal).choices.items()
    }


def test_the_0_6_dbc_is_odrives_own_definition_of_the_line() -> None:
    """Every message of dbc/odrive_cansimple.dbc has ODrive's id, length and signals, and
    encodes to the bytes ODrive's definition packs; decodes back the same."""
    official = official_06_messages()
    ours = cantools.database.load_file(str(ODRIVE_DBC), strict=True)
    for m in ours.messages:
        cmd, length, signals = official[m.name]
        assert (m.frame_id, m.length) == (cmd, length), m.name
        spec = sorted((s.name, s.start, s.length, s.scale, s.is_float, s.is_signed) for s in m.signals)
        theirs = sorted(
            (sig, start, bits, scale, ctype == "float", ctype == "float" or ctype.startswith("int"))
            for ctype, sig, start, bits, scale in signals
        )
        assert spec == theirs, m.name
        # the bytes: packed by ODrive's layout (little endian, fields at their bit offsets)
        values = {s.name: (1.5 if s.is_float else 1 if s.length == 1 else 7) for s in m.signals}
        raw = 0
        for ctype, sig, start, bits, _ in signals:
            field = (
                struct.unpack("<I", struct.pack("<f", values[sig]))[0] if ctype == "float" else values[sig]
            )
            raw |= (field & ((1 << bits) - 1)) << start
        expected = raw.to_bytes(length, "little")
        assert m.encode(values, strict=False) == expected, m.name
        assert m.decode(expected, decode_choices=False) == values, m.name


def test_the_0_6_value_tables_are_the_firmwares_enums() -> None:
    db = cantools.database.load_file(str(ODRIVE_DBC), strict=True)
    states = official_06_enum("ODriveAxisState", "AXIS_STATE_")
    assert choices(db, "Heartbeat", "Axis_State") == states
    assert choices(db, "Set_Axis_State", "Axis_Requested_State") == states
    assert choices(db, "Heartbeat", "Axis_Error") == official_06_enum("ODriveError", "ODRIVE_ERROR_")
    assert choices(db, "Set_Controller_Mode", "Control_Mode") == official_06_enum(
        "ODriveControlMode", "CONTROL_MODE_"
    )
    assert choices(db, "Set_Controller_Mode", "Input_Mode") == official_06_enum(
        "ODriveInputMode", "INPUT_MODE_"
    )
    assert choices(db, "Heartbeat", "Procedure_Result") == official_06_enum(
        "ODriveProcedureResult", "PROCEDURE_RESULT_"
    )
    # the bits that moved between the lines
    assert (db.get_message_by_name("Heartbeat").get_signal_by_name("Axis_Error").choices[0x01000000]) == (
        "WATCHDOG_TIMER_EXPIRED"
    )


def test_the_0_5_6_value_tables_are_the_firmwares_enums() -> None:
    text = ENUMS_056.read_text()
    db = cantools.database.load_file(str(odrive_dbc("0.5.6")), strict=True)

    def enum(prefix: str) -> dict[int, str]:
        return {
            int(v, 0): n for n, v in re.findall(rf"^{prefix}(\w+)\s*=\s*(0x[0-9A-Fa-f]+|\d+)", text, re.M)
        }

    assert choices(db, "Heartbeat", "Axis_Error") == enum("AXIS_ERROR_")
    assert choices(db, "Heartbeat", "Axis_State") == enum("AXIS_STATE_")
    assert choices(db, "Set_Controller_Mode", "Control_Mode") == enum("CONTROL_MODE_")


def test_the_emulated_0_6_odrive_takes_odrives_8_byte_and_4_byte_frames() -> None:

    side = ODriveSide(EmulatorSettings(profile="odrive", node_id=NODE, encoder_bits=16, firmware="0.6"))

    def frame(cmd: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=NODE << 5 | cmd, data=data, is_extended_id=False)

    side.action(frame(0x0B, struct.pack("<II", 1, 1)), 0)  # as ODrive's definition packs it: 8 bytes
    assert side.action(frame(0x07, struct.pack("<II", 8, 0)), 0)[0] == "Enable"
    assert side.action(frame(0x0E, struct.pack("<fI", 0.25, 0)), 0) == ("torque", 0.25, None)
    assert side.action(frame(0x0E, struct.pack("<f", -0.5)), 0) == ("torque", -0.5, None)  # 4 bytes
    assert side.action(frame(0x07, struct.pack("<I", 1)), 0)[0] == "Disable"


@pytest.mark.parametrize(("firmware", "clear_length"), [("0.5.6", 0), ("0.6", 1)])
def test_odrive_from_idle_to_closed_loop_and_back(
    virtual_buses: Callable[[str], can.BusABC], firmware: str, clear_length: int
) -> None:
    """From a latched fault (a watchdog that expired in a run before), cleared as asked."""
    channel = f"odrive-{firmware}"
    sniffer = virtual_buses(channel)

    def in_fault(nodes: list[DriveNode]) -> None:
        nodes[0].state, nodes[0].fault = DriveState.FAULT, FaultCode.WATCHDOG

    summary, (node,) = run_against_nodes(
        virtual_buses,
        channel,
        [EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE, firmware=firmware)],  # type: ignore[arg-type]
        {"profile": "odrive", "firmware": firmware, "node_id": NODE, "duration_s": 1.0, "clear_faults": True},
        prepare=in_fault,
    )
    assert summary.error is None and summary.ticks == 1000
    assert summary.saturation_reports == 0
    assert node.state == "Disabled"
    sent, torques = [], 0
    while (m := sniffer.recv(0.0)) is not None:
        if m.arbitration_id in (0x67, 0x6E, 0x78):
            sent.append(m)
        torques += m.arbitration_id == 0x7C
    assert {len(m.data) for m in sent if m.arbitration_id in (0x67, 0x6E)} == {8}  # as the official DBCs
    assert {len(m.data) for m in sent if m.arbitration_id == 0x78} == {clear_length}
    assert (torques > 0) == (firmware == "0.6")  # Get_Torques is a 0.6 message


def test_get_torques_shows_a_clamped_torque(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """The 0.6 drive says which torque it used: a drive-side limit is seen as saturation."""
    summary, _ = run_against_nodes(
        virtual_buses,
        "odrive-clamp",
        [EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE, torque_limit=0.01)],
        {"profile": "odrive", "node_id": NODE, "duration_s": 1.0},
    )
    assert summary.error is None
    assert summary.saturation_reports > 0
    assert summary.saturation.startswith("the drive applied 0.01 N m for a command of")


@pytest.mark.parametrize("firmware", ["0.5.6", "0.6"])
def test_another_senders_drop_to_idle_stops_the_loop_at_once(
    virtual_buses: Callable[[str], can.BusABC], firmware: str
) -> None:
    from scripts.fault_campaign import Intruder

    def idle(msg: can.Message, me: Intruder) -> list[can.Message]:
        if msg.arbitration_id == (NODE << 5 | 0x09) and not me.sent:
            me.sample += 1  # this intruder counts ODrive feedback frames
            if me.sample >= 500:
                return [
                    can.Message(
                        arbitration_id=NODE << 5 | 0x07, data=struct.pack("<I", 1), is_extended_id=False
                    )
                ]
        return []

    channel = f"odrive-idle-{firmware}"
    intruder = Intruder(virtual_buses(channel), idle)
    try:
        summary, _ = run_against_nodes(
            virtual_buses,
            channel,
            [EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE, firmware=firmware)],  # type: ignore[arg-type]
            {"profile": "odrive", "firmware": firmware, "node_id": NODE, "duration_s": 3.0},
        )
    finally:
        intruder.close()
    assert intruder.sent
    # Set_Axis_State is the controller's id: another sender's is seen in the frame it comes in
    assert summary.error.startswith(f"Set_Axis_State (0x{NODE << 5 | 0x07:03X}) came from the bus")
    assert "another sender" in summary.error
    assert summary.ticks <= 501


@pytest.mark.parametrize(
    ("firmware", "setting"), [("0.5.6", "encoder_rate_ms"), ("0.6", "encoder_msg_rate_ms")]
)
def test_a_drive_sending_positions_every_10_ms_is_named_before_the_run(
    virtual_buses: Callable[[str], can.BusABC], firmware: str, setting: str
) -> None:
    """ODrive 0.5.6's default encoder rate is 10 ms: against rate_hz 1000 each position
    would count as one sample where ten passed.  The start-up says so, and which setting."""

    summary, _ = run_against_nodes(
        virtual_buses,
        f"odrive-sparse-{firmware}",
        [
            EmulatorSettings(
                mode="realtime",
                profile="odrive",
                firmware=firmware,
                node_id=NODE,
                odrive=ODriveQuirks(encoder_msg_rate_ms=10.0),  # the firmware's default
            )
        ],
        {
            "profile": "odrive",
            "firmware": firmware,
            "node_id": NODE,
            "duration_s": 1.0,
            "feedback_wait_s": None,
        },
    )
    assert re.fullmatch(
        # how much slower depends on how the emulated drive's thread was scheduled: the
        # median of 8 gaps is 10 ms on a quiet machine, 7 under the whole suite's load
        r"the drive sends a position every \d+\.\d ms and rate_hz = 1000 wants one every 1 ms, "
        r"so each would count as one sample where \d+ passed: "
        rf"set config\.can\.{setting} = 1 on the ODrive axis of node_id {NODE}, or set rate_hz = \d+",
        summary.error,
    ), summary.error
    assert summary.ticks == 0


def test_in_real_time_a_lost_position_counts_two_samples_and_the_log_replays_the_run(
    emulator_process: Callable[..., Any], tmp_path: Path
) -> None:
    """ODrive positions carry no sample count: each is placed by the stream's cadence.
    With 2 % of them dropped, every position the loop observed sits at the drive sample it
    was measured at (the emulated drive stamps each frame with its sample's time on its
    own clock), the samples lost are the frames dropped, and the replay of the log with the
    run's gains lands on the run's final estimates."""
    import threading

    from drive.runtime.app import run_controller
    from drive.tuning.tune import online_settings, tune

    _, url = emulator_process(
        profile="odrive",
        firmware="0.6",
        node_id=NODE,
        mode="realtime",
        torque_limit=1.0,
        faults={"seed": 3, "drop_rate": 0.02, "start_s": 0.2},
    )
    log = tmp_path / "drops.blf"
    summary = run_controller(
        None,
        {
            "profile": "odrive",
            "firmware": "0.6",
            "node_id": NODE,
            "telemetry_every": 0,
            "duration_s": 3.0,
            "controller": {"torque_limit": 1.0, "k1": 7.0, "inertia": 1.0},
            "log": {"file": str(log)},
            # a stall of this shared host of up to 0.5 s is not what is tested (CI had one
            # of 50 ms); the emulated drive's frames carry its clock through one anyway
            "feedback_timeout_ticks": 500,
        },
        {"interface": "socketcand", "channel": url},
        threading.Event(),
    )
    assert summary.error is None, summary.error
    run = online_settings(log, None).read()
    estimates = [m for m in can.LogReader(str(log)) if m.arbitration_id == (NODE << 5 | 0x09)]
    t0 = estimates[0].timestamp
    true_sample = {round(m.timestamp, 6): round((m.timestamp - t0) * 1e3) for m in estimates}
    truth = [true_sample[round(t, 6)] for t in run.feedback_time]
    assert [int(i) - int(run.index[0]) for i in run.index] == [s - truth[0] for s in truth]
    missing = (truth[-1] - truth[0] + 1) - len(truth)
    assert missing > 20 and summary.samples_lost == missing == run.feedback_gaps
    online = next(c for c in tune(log, None, None, None, None, progress=False)["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0


def heartbeat_of(node: DriveNode) -> can.Message:
    (arb, data), *_ = node.side.status(node.state, node.fault, node.applied, -1)
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def give(node: DriveNode, frames: list[tuple[int, bytes]]) -> None:
    for arb, data in frames:
        node.handle(can.Message(arbitration_id=arb, data=data, is_extended_id=False))


@pytest.mark.parametrize("firmware", ["0.5.6", "0.6"])
def test_an_idle_0_5_6_odrive_latches_its_watchdog_and_the_start_up_clears_it(
    virtual_buses: Callable[[str], can.BusABC], firmware: str
) -> None:
    """fw-v0.5.6 checks the watchdog every cycle in every state (main.cpp): an axis no
    controller talks to latches WATCHDOG_TIMER_EXPIRED in IDLE.  The start-up takes that
    for what it is, clears it, and asks for closed loop again; 0.6 latches nothing."""
    settings = EmulatorSettings(profile="odrive", node_id=NODE, firmware=firmware, watchdog_ms=20.0)  # type: ignore[arg-type]
    node = DriveNode(settings, virtual_buses(f"odrive-idle-{firmware}"), Codec())
    for _ in range(30):
        node.advance()
    if firmware == "0.6":
        assert node.state == "Disabled"
        return
    assert node.state == "Fault" and node.fault == "Watchdog"
    profile = ODriveProfile(NODE, odrive_dbc(firmware))
    give(node, profile.startup())
    assert node.state == "Fault"  # closed loop refused while the error is latched
    event = profile.handle(heartbeat_of(node))
    assert event == State("Disabled", detail="axis state IDLE, watchdog expired in IDLE")
    answer = profile.outbox()
    assert [arb for arb, _ in answer] == [NODE << 5 | 0x18, NODE << 5 | 0x07]  # Clear_Errors, closed loop
    give(node, answer)
    assert node.state == "Enabled"
    # a watchdog that expired in a run is the same on the bus; any other error is not cleared
    node.state, node.fault = DriveState.FAULT, FaultCode.INJECTED
    assert profile.handle(heartbeat_of(node)) == State("Fault", "axis error 0x200 (CONTROLLER_FAILED)")


@pytest.mark.parametrize("firmware", ["0.5.6", "0.6"])
def test_the_start_up_feeds_the_watchdog_until_the_heartbeat_says_closed_loop(
    virtual_buses: Callable[[str], can.BusABC], firmware: str
) -> None:
    """The heartbeat goes out on its timer only (here every 500 ms, from the drive's first
    sample); the watchdog (150 ms: longer than a stall of this shared host) runs from the
    closed-loop request on.  Without a zero torque each period meanwhile, every start
    faulted WATCHDOG_TIMER_EXPIRED before the heartbeat said CLOSED_LOOP_CONTROL."""
    summary, (node,) = run_against_nodes(
        virtual_buses,
        f"odrive-feed-{firmware}",
        [
            EmulatorSettings(
                mode="realtime",
                profile="odrive",
                node_id=NODE,
                firmware=firmware,  # type: ignore[arg-type]
                watchdog_ms=150.0,
                odrive=ODriveQuirks(heartbeat_msg_rate_ms=500.0),
            )
        ],
        {
            "profile": "odrive",
            "firmware": firmware,
            "node_id": NODE,
            "duration_s": 0.3,
            "feedback_wait_s": None,
            "feedback_timeout_ticks": 500,  # a stall of this shared host is not what is tested
        },
    )
    assert summary.error is None, summary.error
    assert summary.ticks > 250
    # 0.5.6's latch in IDLE, before the start-up (which clears it) and after the stop, at most
    assert node.stats.watchdog_faults <= (2 if firmware == "0.5.6" else 0)


def test_vel_limit_holds_the_torque_in_torque_control_and_overspeed_disarms(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """controller.cpp: torque within (+-vel_limit - vel) * vel_gain; beyond 1.2 vel_limit
    the axis disarms (the factory's 2 turn/s and 1/6 N m/(turn/s))."""
    factory = ODriveQuirks(vel_limit=2.0)
    side = ODriveSide(EmulatorSettings(profile="odrive", node_id=NODE, odrive=factory))
    side.control_mode = side.db.torque_control
    turn = 2 * 3.141592653589793
    assert side.limited(5.0, 0.0, 0.0) == pytest.approx(2.0 / 6.0)  # at rest: 1/3 N m at most
    assert side.limited(0.1, 1.0 * turn, 0.0) == pytest.approx(0.1)
    assert side.limited(0.1, 2.2 * turn, 0.0) == pytest.approx(-0.2 / 6.0)  # beyond it: against the command
    assert not side.overspeed
    assert side.limited(0.1, 2.5 * turn, 0.0) == 0.0 and side.overspeed
    node = DriveNode(
        EmulatorSettings(
            mode="lockstep", profile="odrive", node_id=NODE, odrive=factory, initial_velocity=16.0
        ),
        virtual_buses("odrive-overspeed"),
        Codec(),
    )
    give(node, ODriveProfile(NODE).startup())
    node.advance()
    assert node.state == "Fault" and node.fault == "Overspeed"
    assert ODriveProfile(NODE).handle(heartbeat_of(node)) == State(
        "Fault", "axis error 0x8000 (VELOCITY_LIMIT_VIOLATION)"
    )


def test_the_envelope_keeps_under_the_odrives_vel_limit_and_names_it() -> None:
    from drive.settings.controller import DriveSettings, ODriveSettings, load_settings

    factory = DriveSettings(profile="odrive")
    assert factory.controller_config().envelope.speed_limit == pytest.approx(
        0.9 * 2.0 * 2 * 3.141592653589793
    )
    assert DriveSettings(
        profile="odrive", odrive=ODriveSettings(vel_limit=None)
    ).controller_config().envelope.speed_limit == (float("inf"))
    with pytest.raises(
        ConfigError, match=r"speed_limit: 20 rad/s.*the ODrive's vel_limit 2 turn/s \(12.6 rad/s"
    ):
        load_settings(None, {"profile": "odrive", "controller": {"envelope": {"speed_limit": 20.0}}})


def test_a_remote_frame_is_answered_and_the_extra_estimate_does_not_stop_the_run(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """Another node polls Get_Encoder_Estimates by remote frame every 7 samples: the
    drive answers each (can_simple.cpp), and the loop drops the extra estimates as it
    drops repetitions, with no error."""
    poll = can.Message(arbitration_id=NODE << 5 | 0x09, is_remote_frame=True, is_extended_id=False, dlc=8)

    def polled(nodes: list[DriveNode]) -> None:
        def on_sample(node: DriveNode) -> None:
            if node.sample % 7 == 0 and node.state == "Enabled":
                node.handle(poll)

        nodes[0].on_sample = on_sample

    summary, _ = run_against_nodes(
        virtual_buses,
        "odrive-rtr",
        [EmulatorSettings(mode="realtime", profile="odrive", node_id=NODE)],
        {
            "profile": "odrive",
            "node_id": NODE,
            "duration_s": 0.5,
            "feedback_wait_s": None,
            "feedback_timeout_ticks": 500,
        },
        prepare=polled,
    )
    assert summary.error is None, summary.error
    assert summary.repeated_frames > 40 and summary.invalid_frames == 0


def test_node_63_is_the_unaddressed_id_of_0_6() -> None:
    with pytest.raises(
        ConfigError, match=r"ODrive node_id 63: firmware 0\.6 keeps it for an axis with no node id"
    ):
        ODriveProfile(63)
    assert ODriveProfile(63, odrive_dbc("0.5.6")).db.ids["Heartbeat"] == 63 << 5 | 0x01


def test_drive_clear_fault_clears_a_latched_odrive(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """A controller killed mid-run leaves WATCHDOG_TIMER_EXPIRED latched; ``drive
    clear-fault`` sends Clear_Errors (it sent nothing, and answered "not cleared")."""
    import threading

    from drive.runtime.app import clear_drive_faults

    node = DriveNode(EmulatorSettings(profile="odrive", node_id=NODE), virtual_buses("odrive-clear"), Codec())
    node.state, node.fault = DriveState.FAULT, FaultCode.WATCHDOG
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    try:
        still = clear_drive_faults(
            None, {"profile": "odrive", "node_id": NODE}, {"interface": "virtual", "channel": "odrive-clear"}
        )
    finally:
        node.stop.set()
        thread.join(timeout=5)
    assert still == []
    assert node.state == "Disabled"


def test_a_0_6_odrive_that_sends_no_get_torques_is_named_in_the_notes(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """Get_Torques is off from the factory: the run goes on, and says what it could not check."""
    summary, _ = run_against_nodes(
        virtual_buses,
        "odrive-no-torques",
        [
            EmulatorSettings(
                mode="lockstep", profile="odrive", node_id=NODE, odrive=ODriveQuirks(torques_msg_rate_ms=None)
            )
        ],
        {"profile": "odrive", "node_id": NODE, "duration_s": 0.2},
    )
    assert summary.error is None, summary.error
    assert summary.notes == [
        "no Get_Torques came (off from the factory), so the torque the drive applied was not held to "
        f"the commands: set config.can.torques_msg_rate_ms = 10 on the ODrive axis of node_id {NODE}"
    ]


def test_another_tools_mode_change_shows_in_the_setpoint_and_stops_the_run(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """Set_Input_Torque is a feed-forward outside torque control (controller.cpp), so a
    drive another tool put in velocity control goes on taking our frames; its Get_Torques
    setpoint is then its own loop's, not ours.  The emulated drive took the frames for
    nothing: in real time its zero setpoint passed for saturation; in lockstep, where they
    no longer ended a sample, the run stalled until its feedback timeout."""
    velocity = ODriveDatabase(NODE).encode(
        "Set_Controller_Mode",
        {"Control_Mode": 2, "Input_Mode": 1},  # VELOCITY_CONTROL, PASSTHROUGH
    )

    def switched(nodes: list[DriveNode]) -> None:
        def on_sample(node: DriveNode) -> None:
            if node.sample == 300:
                node.handle(can.Message(arbitration_id=velocity[0], data=velocity[1], is_extended_id=False))

        nodes[0].on_sample = on_sample

    summary, _ = run_against_nodes(
        virtual_buses,
        "odrive-mode-change",
        [EmulatorSettings(mode="lockstep", profile="odrive", node_id=NODE)],
        {"profile": "odrive", "node_id": NODE, "duration_s": 1.0, "controller": {"k1": 3.0}},
        prepare=switched,
    )
    assert summary.error is not None and "applied torque is not ours" in summary.error, summary.error
    assert "0x1007" not in summary.error  # an ODrive takes each command at once: no window to miss
    assert summary.ticks < 330
