"""Property-based tests: codec round trips, decoder robustness, bounded observer."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from drive.core.observer import FrictionObserver, ObserverParams, ObserverState
from drive.errors import DriveError
from drive.protocol.codec import Codec, Telemetry
from scripts.bench_loop import CantoolsCodec

CODEC = Codec()
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


samples = st.integers(0, 2**40)
TELEMETRY_SIGNALS = (
    "SpeedEstimate",
    "TrackingError",
    "Theta1Hat",
    "Theta2Hat",
    "ExcitationLevel",
    "TelemetryTick",
)


@given(torque=st.floats(min_value=-838.0, max_value=838.0), counter=st.integers(0, 15), sample=samples)
def test_command_round_trip(torque: float, counter: int, sample: int) -> None:
    cmd = CODEC.command.decode(CODEC.command.encode((torque, counter, sample)))
    assert (cmd.counter, cmd.sample) == (counter, sample & 0xFFFF)
    assert abs(cmd.torque - torque) <= CODEC.torque_resolution / 2 + 1e-9


@given(
    counts=st.integers(-(2**31), 2**31 - 1),
    counter=st.integers(0, 15),
    sample=samples,
    age=st.integers(0, 15),
)
def test_feedback_round_trip(counts: int, counter: int, sample: int, age: int) -> None:
    fb = CODEC.feedback.decode(CODEC.feedback.encode((counts, counter, sample, age)))
    assert (fb.position, fb.counter, fb.sample, fb.applied_age) == (counts, counter, sample & 0xFFFF, age)


@given(
    state=st.sampled_from(["Disabled", "Enabled", "Fault"]),
    fault=st.sampled_from(["None", "Watchdog", "EmergencyStop", "InvalidCommand", "Injected"]),
    applied=st.floats(min_value=-838.0, max_value=838.0),
    sample=samples,
)
def test_status_round_trip(state: str, fault: str, applied: float, sample: int) -> None:
    status = CODEC.decode(
        CODEC.status.frame_id, CODEC.status.encode((state, fault, applied, sample, sample % 16))
    )
    assert status is not None and status.sample == sample & 0xFFFF  # type: ignore[union-attr]
    assert status is not None and status.state == state and status.fault == fault  # type: ignore[union-attr]
    assert abs(status.applied_torque - applied) <= 0.00005 + 1e-9  # type: ignore[union-attr]


@given(values=st.tuples(finite, finite, finite, finite, finite), tick=st.integers(0, 2**32 - 1))
def test_telemetry_round_trip(values: tuple[float, ...], tick: int) -> None:
    sent = Telemetry(*values, tick)
    frames = CODEC.telemetry.encode(sent)
    decoded: dict[str, float] = {}
    assembler = CODEC.telemetry.assembler()
    got = [assembler.feed(arb, data) for arb, data in frames]
    for arb, data in frames:
        decoded.update(CODEC.db.decode_message(arb, data))  # type: ignore[arg-type]
    assert got[:2] == [None, None] and got[2] == Telemetry(*(decoded[n] for n in TELEMETRY_SIGNALS))
    assert decoded["TelemetryTick"] == tick
    for name, value in zip(TELEMETRY_SIGNALS, values, strict=False):
        assert math.isclose(decoded[name], value, rel_tol=1e-6, abs_tol=1e-30)


@settings(max_examples=300)
@given(
    arb=st.sampled_from([0x101, 0x102, 0x110, 0x120, 0x200, 0x201, 0x202, 0x300, 0x7FF]),
    data=st.binary(min_size=0, max_size=8),
)
def test_decoder_raises_only_project_errors(arb: int, data: bytes) -> None:
    try:
        CODEC.decode(arb, data)
        if arb in CODEC.telemetry.ids:
            CODEC.telemetry.assembler().feed(arb, data)
    except DriveError:
        pass


@settings(max_examples=50, deadline=None)
@given(
    k1=st.floats(min_value=0.5, max_value=10.0),
    steps=st.lists(
        st.tuples(st.floats(min_value=-3.0, max_value=3.0), st.floats(min_value=-20.0, max_value=20.0)),
        min_size=50,
        max_size=50,
    ),
)
def test_observer_stays_bounded_for_bounded_inputs(k1: float, steps: list[tuple[float, float]]) -> None:
    # a plant that moves at a bounded speed v under a bounded input u, repeated for 20 s
    obs = FrictionObserver(ObserverParams(k1=k1), ObserverState())
    dt = 1e-3
    for _ in range(400):
        for v, u in steps:
            obs.update(v * dt, u, dt)
    assert obs.is_finite()
    assert abs(obs.x2hat) < 1e3
    assert abs(obs.theta1_hat) < 1e4 and abs(obs.theta2_hat) < 1e4


FAST, OLD = CODEC, CantoolsCodec()  # compiled layouts and crcmod; cantools for everything (the old path)


@given(torque=st.floats(min_value=-838.0, max_value=838.0), counter=st.integers(0, 15), sample=samples)
def test_compiled_command_layout_is_cantools(torque: float, counter: int, sample: int) -> None:
    data = FAST.command.encode((torque, counter, sample))
    assert data == OLD.command.encode((torque, counter, sample))
    assert FAST.command.decode(data) == OLD.command.decode(data)


@given(
    counts=st.integers(-(2**31), 2**31 - 1),
    counter=st.integers(0, 15),
    sample=samples,
    age=st.integers(0, 15),
)
def test_compiled_feedback_layout_is_cantools(counts: int, counter: int, sample: int, age: int) -> None:
    data = FAST.feedback.encode((counts, counter, sample, age))
    assert data == OLD.feedback.encode((counts, counter, sample, age))
    fast, old = FAST.feedback.decode(data), OLD.feedback.decode(data)
    assert fast == old and type(fast.position) is type(old.position)


@given(
    state=st.sampled_from(["Disabled", "Enabled", "Fault"]),
    fault=st.sampled_from(["None", "Watchdog", "EmergencyStop", "InvalidCommand", "Injected"]),
    applied=st.floats(min_value=-838.0, max_value=838.0),
    counter=st.integers(0, 15),
    sample=samples,
    command=st.sampled_from(["Enable", "Disable", "ClearFault", "EmergencyStop"]),
)
def test_compiled_status_and_control_are_cantools(
    state: str, fault: str, applied: float, counter: int, sample: int, command: str
) -> None:
    status = (state, fault, applied, sample, counter)
    data = FAST.status.encode(status)
    assert data == OLD.status.encode(status)
    assert FAST.status.decode(data) == OLD.status.decode(data)
    control = FAST.control.encode((command, counter))
    assert control == OLD.control.encode((command, counter))
    assert FAST.control.decode(control) == OLD.control.decode(control) == (command, counter)


@given(frame=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_fast_crc_is_cantools_autosar(frame: bytes, data_id: int) -> None:
    from cantools.autosar.end_to_end import compute_profile2_crc

    from drive.protocol.e2e import Profile2Crc, profile2_crc

    expected = compute_profile2_crc(frame, data_id)
    assert profile2_crc(frame, bytes((data_id,))) == expected
    assert Profile2Crc(data_id).of_payload(frame[1:]) == expected  # the tick's: a table for the id


def test_crc_check_value() -> None:
    from drive.protocol.e2e import _crc8h2f

    assert _crc8h2f(b"123456789") == 0xDF  # CRC-8/AUTOSAR's check value


def _verdict(codec: Codec | CantoolsCodec, data: bytes) -> object:
    """What a decoder makes of a frame: its fields, or the message it refuses it with."""
    try:
        return codec.feedback.decode(data)
    except DriveError as exc:
        return f"refused: {exc}"


@given(
    frame=st.one_of(
        st.binary(min_size=8, max_size=8),  # noise: nearly all of it fails the CRC
        st.tuples(
            st.integers(-(2**31), 2**31 - 1),
            st.integers(0, 15),
            samples,
            st.integers(0, 15),
            st.integers(-1, 63),
        ),  # a genuine frame, one of its bits flipped (-1: none)
    )
)
def test_compiled_decoders_refuse_what_cantools_refuses(
    frame: bytes | tuple[int, int, int, int, int],
) -> None:
    """Both decoders take the same frames, to the same fields, and refuse the same, with the
    same message."""
    if isinstance(frame, tuple):
        data = bytearray(OLD.feedback.encode(frame[:4]))
        if frame[4] >= 0:
            data[frame[4] // 8] ^= 1 << (frame[4] % 8)
        frame = bytes(data)
    fast, old = _verdict(FAST, frame), _verdict(OLD, frame)
    assert fast == old
    assert not isinstance(old, str) or "CRC mismatch" in old


# every signal in whole bytes: the layout unpacks them with one struct call, not shifts
WHOLE_BYTES_DBC = """VERSION ""
BO_ 1 Whole: 8 Node
 SG_ Small : 0|8@1- (1,0) [-128|127] "" Node
 SG_ Scaled : 8|16@1+ (0.5,-3) [-3|32764.5] "" Node
 SG_ Wide : 32|32@1- (1,0) [-2147483648|2147483647] "" Node
"""


@given(data=st.binary(min_size=8, max_size=8))
def test_whole_byte_layouts_decode_as_cantools(data: bytes) -> None:
    """Floats (telemetry, truth) and plain, signed or scaled integers that fill whole bytes
    decode as cantools decodes them, bit for bit (NaN as NaN) and type for type."""
    import cantools

    from drive.protocol.layout import Layout

    whole = cantools.database.load_string(WHOLE_BYTES_DBC, "dbc").get_message_by_name("Whole")
    messages = [CODEC.db.get_message_by_frame_id(i) for i in (*CODEC.telemetry.ids, CODEC.truth.frame_id)]
    for message in (*messages, whole):
        names = [s.name for s in message.signals]
        layout = Layout(message, names)
        assert layout._whole_bytes(), message.name  # the struct path, not the shifts
        theirs = message.decode(data, decode_choices=False, scaling=True)
        for name, mine in zip(names, layout.decode(data), strict=True):
            assert type(mine) is type(theirs[name]), name
            assert mine == theirs[name] or (math.isnan(mine) and math.isnan(theirs[name])), name


# Motorola signals as MIT-mode motors pack them: 12-bit fields across byte boundaries
BIG_ENDIAN_DBC = """VERSION ""
BO_ 1 Big: 8 Node
 SG_ P : 7|16@0+ (1,0) [0|65535] "" Node
 SG_ V : 23|12@0+ (1,0) [0|4095] "" Node
 SG_ K : 27|12@0+ (1,0) [0|4095] "" Node
 SG_ S : 47|12@0- (0.5,1) [-1023|1024.5] "" Node
 SG_ T : 51|12@0+ (1,0) [0|4095] "" Node
"""


@given(data=st.binary(min_size=8, max_size=8))
def test_big_endian_layouts_are_cantools(data: bytes) -> None:
    """Big-endian signals, plain, signed and scaled, 12 bits across byte boundaries: the
    generated layout decodes every frame as cantools does and encodes it back to the
    same bytes."""
    import cantools

    from drive.protocol.layout import Layout

    message = cantools.database.load_string(BIG_ENDIAN_DBC, "dbc").get_message_by_name("Big")
    names = [s.name for s in message.signals]
    layout = Layout(message, names)
    assert layout.order == "big"
    theirs = message.decode(data, decode_choices=False, scaling=True)
    mine = layout.decode(data)
    assert mine == tuple(theirs[n] for n in names)
    assert layout.encode(mine) == bytes(message.encode(theirs, strict=False, scaling=True)) == data
