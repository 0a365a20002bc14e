"""The DBC and the codec: strict loading, golden bytes, round trips, refusals."""

from __future__ import annotations

import struct
from pathlib import Path

import cantools
import pytest

from drive.errors import ConfigError, FrameError
from drive.protocol.codec import DEFAULT_DBC, Codec, DriveControl, DriveStatus, Telemetry, Truth
from drive.protocol.drivetime import SampleClock
from drive.protocol.e2e import CounterCheck, E2EStatus, E2EWindow


def crc8h2f(data: bytes) -> int:
    """AUTOSAR CRC8H2F (poly 0x2F, init and final XOR 0xFF), bit by bit: the test's oracle."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


def test_dbc_loads_strictly_with_ids_ordered_by_priority() -> None:
    db = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids["TorqueCommand"] == min(ids.values())  # highest priority on the bus
    assert ids["TorqueCommand"] < ids["EncoderFeedback"] < ids["DriveStatus"] < ids["DriveControl"]
    assert db.get_message_by_name("TorqueCommand").cycle_time == 1
    assert db.get_message_by_name("EncoderFeedback").cycle_time == 1


def test_every_message_round_trips(codec: Codec) -> None:
    db = codec.db
    for msg in db.messages:
        values = {}
        for sig in msg.signals:
            if sig.choices:
                values[sig.name] = max(sig.choices)
            elif sig.is_float:
                values[sig.name] = 1.25
            else:
                values[sig.name] = sig.maximum if sig.scale == 1 else round(sig.maximum * 0.5, 4)
        decoded = msg.decode(msg.encode(values), decode_choices=False)
        for name, value in values.items():
            assert decoded[name] == pytest.approx(value, abs=1e-9), (msg.name, name)


def test_torque_command_golden_bytes(codec: Codec) -> None:
    data = codec.command.encode((12.3456, 3, 0x1234))
    # counter 3; torque raw 123456 = 0x01E240 in bytes 2-4; answered sample in bytes 5-6
    body = bytes.fromhex("0340e201341200")
    assert data == bytes([crc8h2f(body + bytes([49]))]) + body
    cmd = codec.command.decode(data)
    assert (cmd.torque, cmd.counter, cmd.sample) == (pytest.approx(12.3456), 3, 0x1234)


def test_feedback_golden_bytes(codec: Codec) -> None:
    data = codec.feedback.encode((-12345, 15, 0xBEEF, 1))
    body = bytes([0x1F]) + struct.pack("<i", -12345) + bytes.fromhex("efbe")  # age 1 in the high nibble
    assert data == bytes([crc8h2f(body + bytes([50]))]) + body
    fb = codec.feedback.decode(data)
    assert fb == (-12345, 15, 0xBEEF, 1) and type(fb.position) is int  # counts: an integer
    assert codec.feedback.decode(codec.feedback.encode((0, 17, 0x1BEEF, 1))) == (0, 1, 0xBEEF, 1)  # wrapped


def test_status_control_telemetry_truth_golden_bytes(codec: Codec) -> None:
    status = codec.status.encode(("Enabled", "None", 1.5, 0x0102, 2))
    body = bytes.fromhex("1200983a000201")  # counter 2, state 1; fault 0; 15000 = 0x3A98; sample
    assert status == bytes([crc8h2f(body + bytes([51]))]) + body
    control = codec.control.encode(("Enable", 5))
    assert control == bytes([crc8h2f(bytes.fromhex("0501") + bytes([52]))]) + bytes.fromhex("0501")
    assert codec.control.encode(("Disable", 0))[2] == 2
    assert codec.control.encode(("EmergencyStop", 0))[2] == 4
    frames = codec.telemetry.encode(Telemetry(1.5, -0.25, 0.4, 1.0, 2.0, 7))
    assert frames == [
        (0x200, struct.pack("<ff", 1.5, -0.25)),
        (0x201, struct.pack("<ff", 0.4, 1.0)),
        (0x202, struct.pack("<fI", 2.0, 7)),
    ]
    assert codec.truth.encode((0.5, 1e-5)) == struct.pack("<ff", 0.5, 1e-5)


def test_decode_records(codec: Codec) -> None:
    status = codec.status.encode(("Fault", "Watchdog", -2.0, 9, 4))
    assert codec.decode(codec.status.frame_id, status) == DriveStatus("Fault", "Watchdog", -2.0, 9, 4)
    assert codec.decode(codec.control.frame_id, codec.control.encode(("ClearFault", 7))) == DriveControl(
        "ClearFault", 7
    )
    truth = codec.decode(codec.truth.frame_id, codec.truth.encode((0.5, 0.25)))
    assert truth == Truth(0.5, 0.25)
    assert codec.decode(0x7FF, b"") is None


def test_corrupt_frames_are_refused(codec: Codec) -> None:
    good = codec.feedback.encode((100, 1, 1, 0))
    bad_crc = bytes([good[0] ^ 0x01]) + good[1:]
    with pytest.raises(FrameError, match=r"EncoderFeedback \(0x102\): CRC mismatch"):
        codec.feedback.decode(bad_crc)
    flipped = good[:3] + bytes([good[3] ^ 0x10]) + good[4:]
    with pytest.raises(FrameError, match="CRC"):
        codec.feedback.decode(flipped)
    with pytest.raises(FrameError, match="length 7, expected 8"):
        codec.feedback.decode(good[:7])
    with pytest.raises(FrameError, match="CRC"):
        codec.decode(codec.control.frame_id, b"\x00\x00\x01")  # an unprotected request is refused
    body = bytes.fromhex("0009")  # a protected request whose command is not in the table
    with pytest.raises(FrameError, match="not in its value table"):
        codec.decode(codec.control.frame_id, bytes([crc8h2f(body + bytes([52]))]) + body)


def test_counter_check() -> None:
    check = CounterCheck(max_delta=3)
    assert check.check(14, b"a") is E2EStatus.OK
    assert check.check(15, b"b") is E2EStatus.OK
    assert check.check(15, b"b") is E2EStatus.REPEATED
    assert check.check(15, b"c") is E2EStatus.INTERLEAVED  # same counter, other content
    assert check.check(2, b"d") is E2EStatus.OK_SOME_LOST  # 15 -> 2 wraps: two frames lost
    assert check.lost == 2
    assert check.check(0, b"e") is E2EStatus.INTERLEAVED  # a skipped one came back: two senders
    assert check.check(1, b"e") is E2EStatus.INTERLEAVED
    assert check.describe(1) == "counter 1 after 2, which jumped 3: a skipped one came back"
    assert check.check(15, b"e") is E2EStatus.WRONG_SEQUENCE  # older than the jump: a replay
    assert check.check(3, b"f") is E2EStatus.OK
    assert check.check(2, b"g") is E2EStatus.WRONG_SEQUENCE  # old, after a step of one
    assert check.check(12, b"h") is E2EStatus.WRONG_SEQUENCE  # far ahead


def test_e2e_window_goes_invalid_and_stays() -> None:
    window = E2EWindow(window=8, max_errors=2)
    for status in (E2EStatus.ERROR, E2EStatus.OK, E2EStatus.WRONG_SEQUENCE, E2EStatus.REPEATED):
        assert window.record(status)
    for _ in range(8):  # the two errors leave the window
        assert window.record(E2EStatus.OK)
    assert window.in_window == 0
    assert window.record(E2EStatus.ERROR) and window.record(E2EStatus.ERROR)
    assert not window.record(E2EStatus.ERROR)  # three in eight
    assert not window.record(E2EStatus.OK)  # latched
    window.reset()
    assert window.record(E2EStatus.OK)


def test_sample_clock_unwraps_and_refuses_old_frames() -> None:
    clock = SampleClock(bits=16)
    assert clock.advance(65534) == 1 and clock.sample == 65534
    assert clock.advance(1) == 3 and clock.sample == 65537  # wrapped, two samples lost
    assert clock.advance(1) == 0  # repeated
    assert clock.advance(65535) == 0  # older
    assert clock.near(65535) == 65535 and clock.near(5) == 65541
    assert clock.advance(1 + 32767) == 32767 == clock.max_gap


def edited_dbc(tmp_path: Path, name: str, *edits: tuple[str, str]) -> Path:
    """The built-in DBC with each ``(old, new)`` text replaced, written to ``name``."""
    text = DEFAULT_DBC.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("edits", "said"),
    [
        ([("SG_ Torque :", "SG_ TorqueX :")], r"broken.dbc: message 'TorqueCommand' has no signal 'Torque'"),
        (  # a protected message whose CRC is not where profile 2 puts it
            [
                ("SG_ DriveStatus_CRC : 0|8@1+", "SG_ DriveStatus_CRC : 56|8@1+"),
                ("SG_ StatusSample : 48|16@1+", "SG_ StatusSample : 48|8@1+"),
            ],
            r"broken.dbc: DriveStatus.DriveStatus_CRC: E2E profile 2 puts the CRC in byte 0",
        ),
        (  # a state the loop has no name for
            [('1 "Enabled" 2 "Fault" ;', '1 "Enabled" 2 "Fault" 3 "Calibrating" ;')],
            r"broken.dbc: the value table of DriveStatus.DriveState names Calibrating, Disabled, Enabled, "
            r"Fault; expected Disabled, Enabled, Fault \(DriveState\)",
        ),
    ],
)
def test_a_dbc_without_what_a_role_needs_is_refused_by_name(
    tmp_path: Path, edits: list[tuple[str, str]], said: str
) -> None:
    with pytest.raises(ConfigError, match=said):
        Codec(edited_dbc(tmp_path, "broken.dbc", *edits))


def test_missing_and_malformed_dbc(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"none\.dbc: no such file \(a DBC file\)"):
        Codec(tmp_path / "none.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc")
    with pytest.raises(ConfigError, match=r"bad\.dbc: not a valid DBC file"):
        Codec(bad)


def test_torque_signal_must_hold_the_limit(codec: Codec) -> None:
    codec.check_torque_limit(100.0)
    with pytest.raises(ConfigError, match=r"cannot hold the torque limit 1000 N m"):
        codec.check_torque_limit(1000.0)


@pytest.mark.parametrize(
    ("unit", "value", "expected"), [("revolutions", 0.25, 1.5707963), ("radians", 0.5, 0.5)]
)
def test_position_unit_is_a_role(tmp_path: Path, unit: str, value: float, expected: float) -> None:
    import can

    from drive.protocol.codec import Roles
    from drive.protocol.profile import Position
    from drive.protocol.profiles.builtin import BuiltinProfile

    text = (
        DEFAULT_DBC.read_text().replace(
            'SG_ Position : 16|32@1- (1,0) [-2147483648|2147483647] "counts"',
            'SG_ Position : 16|32@1- (1,0) [-1E+038|1E+038] "rev"',
        )
        + "SIG_VALTYPE_ 258 Position : 1;\n"
    )
    path = tmp_path / "float_position.dbc"
    path.write_text(text)
    codec = Codec(path, Roles(position_unit=unit))  # type: ignore[arg-type]
    profile = BuiltinProfile(codec, encoder_bits=16)
    msg = can.Message(
        arbitration_id=codec.feedback.frame_id,
        data=codec.feedback.encode((value, 1, 1, 15)),
        is_extended_id=False,
    )  # type: ignore[arg-type]
    event = profile.handle(msg)
    assert isinstance(event, Position)
    assert event.value == pytest.approx(expected)


def test_socketcan_gets_kernel_filters_from_the_profiles(codec: Codec) -> None:
    from drive.base.bus import socketcan_config
    from drive.runtime.run import make_axes, own_ids
    from drive.settings.controller import load_settings

    settings = load_settings(None)
    axes = make_axes(settings)
    watched = own_ids(settings, axes, codec.telemetry)
    assert watched == {codec.command.frame_id, codec.control.frame_id, *codec.telemetry.ids}
    config = socketcan_config({"interface": "socketcan", "channel": "can0"}, axes, watched)
    assert config["receive_own_messages"] is False
    # what the loop reads, and its own ids, which it watches for another sender
    assert [f["can_id"] for f in config["can_filters"]] == sorted(
        {codec.feedback.frame_id, codec.status.frame_id} | watched
    )
    assert socketcan_config({"interface": "virtual"}, axes, watched) == {"interface": "virtual"}
    assert socketcan_config({"interface": "socketcan", "can_filters": []}, axes, watched)["can_filters"] == []


def test_the_state_and_fault_enums_are_the_dbcs_tables() -> None:
    """``DriveState`` and ``FaultCode`` name what the built-in DBC's value tables name, in
    the same words: the DBC stays the one place they are written, and a test holds the
    two together."""
    from drive.protocol.codec import DEFAULT_DBC
    from drive.protocol.states import DriveState, FaultCode

    db = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
    status = db.get_message_by_name("DriveStatus")
    for enum, signal in ((DriveState, "DriveState"), (FaultCode, "FaultCode")):
        table = {str(v) for v in status.get_signal_by_name(signal).choices.values()}
        assert {m.value for m in enum} == table, signal


def test_a_status_decodes_to_the_enums_and_a_summary_says_their_names() -> None:
    import json

    from drive.protocol.states import ControlCommand, DriveState, FaultCode

    codec = Codec()
    data = codec.status.encode((DriveState.FAULT, FaultCode.WATCHDOG, 0.0, 7, 3))
    status = codec.status.decode(data)
    assert status.state is DriveState.FAULT and status.fault is FaultCode.WATCHDOG
    assert (
        json.dumps({"state": status.state, "fault": status.fault})
        == '{"state": "Fault", "fault": "Watchdog"}'
    )
    control = codec.control.decode(codec.control.encode((ControlCommand.DISABLE, 1)))
    assert control.command is ControlCommand.DISABLE


def test_a_message_that_does_not_compile_goes_through_cantools(tmp_path: Path) -> None:
    """A user's DBC with a big-endian torque: the command role keeps cantools for it, with
    the same record, the same wrapping of its integers and the same E2E protection."""
    from drive.protocol.message import CantoolsLayout

    path = edited_dbc(
        tmp_path, "big_endian.dbc", ("SG_ Torque : 16|24@1- (0.0001,0)", "SG_ Torque : 23|24@0- (0.0001,0)")
    )
    codec = Codec(path)
    assert isinstance(codec.command._pack.__self__, CantoolsLayout)  # type: ignore[attr-defined]
    data = codec.command.encode((-12.3456, 19, 0x1_0005))
    msg = codec.db.get_message_by_name("TorqueCommand")
    values = msg.decode(data, decode_choices=False)
    assert values["Torque"] == pytest.approx(-12.3456) and values["TorqueCommand_Counter"] == 3
    assert values["AnsweredSample"] == 5
    assert data[0] == crc8h2f(data[1:] + bytes([49]))
    cmd = codec.command.decode(data)
    assert cmd == (pytest.approx(-12.3456), 3, 5)
    with pytest.raises(FrameError, match=r"TorqueCommand \(0x101\): CRC mismatch"):
        codec.command.decode(bytes([data[0] ^ 1]) + data[1:])
    with pytest.raises(FrameError, match="length 7, expected 8"):
        codec.command.decode(data[:7])


def test_a_name_not_in_the_table_is_refused(codec: Codec) -> None:
    with pytest.raises(ConfigError, match=r"DriveControl.ControlCommand: no value 'Reboot' in its table"):
        codec.control.encode(("Reboot", 0))
