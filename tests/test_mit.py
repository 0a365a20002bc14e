"""MIT mode (profile mit): the codec against the protocol's own bytes, the loop against the
emulated motor, and every way a reply can fail to be trusted."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can
import pytest

import drive as api
from drive.errors import ConfigError, FrameError, SafetyFault
from drive.protocol.profiles.mit import ENTER, EXIT, PRESETS, ZERO, MitCodec, MitProfile, from_code, to_code
from drive.settings.controller import DriveSettings
from drive.settings.schema import from_mapping
from drive.tuning.tune import tune
from tests.conftest import lockstep_loop, mit_motor, monitor_view

MIT = {"profile": "mit", "node_id": 1, "mit": {"preset": "ak80-9"}}
LOCKSTEP = {**MIT, "clock": "drive", "feedback_wait_s": 5.0, "controller": {"torque_limit": 10.0, "k1": 7.0}}


def run(
    seconds: float, emulator: dict[str, Any] | None = None, log: Path | None = None, **settings: Any
) -> Any:
    """The loop against the emulated motor on the in-process bus, in lockstep."""
    keys = {"torque_limit": 10.0, **MIT, **(emulator or {})}
    return lockstep_loop(keys, {**LOCKSTEP, **settings}, seconds, log)


def test_the_special_frames_are_the_protocols_bytes() -> None:
    codec = MitCodec(1, PRESETS["ak80-9"].ranges)
    assert codec.special(ENTER) == bytes.fromhex("fffffffffffffffc")
    assert codec.special(EXIT) == bytes.fromhex("fffffffffffffffd")
    assert codec.special(ZERO) == bytes.fromhex("fffffffffffffffe")


def test_a_torque_command_is_kp_kd_zero_and_the_nearest_code() -> None:
    codec = MitCodec(1, PRESETS["ak80-9"].ranges)  # T ±18 N m
    data = codec.torque(1.0)
    p, v, kp, kd, t = codec.command_fields(data)
    assert (kp, kd) == (0, 0) and p == to_code(0.0, -12.5, 12.5, 16) and v == to_code(0.0, -50, 50, 12)
    assert t == round(19 * 4095 / 36)
    # what the motor decodes is what the observer is fed; zero torque has no code
    assert codec.quantize(1.0) == from_code(t, -18, 18, 12)
    assert abs(codec.quantize(0.0)) == pytest.approx(18 / 4095)
    # the bits: 16 of position, then 12 each, big-endian, as the protocol packs them
    raw = int.from_bytes(data, "big")
    assert [raw >> 48, raw >> 36 & 0xFFF, raw >> 24 & 0xFFF, raw >> 12 & 0xFFF, raw & 0xFFF] == [
        p,
        v,
        kp,
        kd,
        t,
    ]


def test_the_loop_tracks_and_estimates_on_the_emulated_motor_as_on_the_builtin_drive() -> None:
    mit = run(3.0)
    assert mit.error is None and mit.stop_reason == "duration reached" and mit.ticks == 3000
    assert mit.invalid_frames == 0 and mit.samples_lost == 0 and mit.torque_inferred_samples == 0
    assert mit.zero_torque == "zero torque delivered and acknowledged (axis0 Disabled)"
    builtin = lockstep_loop({"torque_limit": 10.0}, {k: v for k, v in LOCKSTEP.items() if k not in MIT}, 3.0)
    # the motor's 12-bit torque and 16-bit position cost little against the builtin drive
    assert mit.rms_tracking_error < 1.2 * builtin.rms_tracking_error
    assert mit.theta1_hat == pytest.approx(builtin.theta1_hat, rel=0.05)
    assert mit.theta2_hat == pytest.approx(builtin.theta2_hat, rel=0.05)


def test_tune_replays_a_logged_mit_run_to_its_own_estimates(tmp_path: Path) -> None:
    log = tmp_path / "mit.blf"
    summary = run(1.5, log=log)
    report = tune(log, None, None, None, None, progress=False)
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0
    assert (online["theta1_hat"], online["theta2_hat"]) == (summary.theta1_hat, summary.theta2_hat)


def test_a_repeated_reply_is_refused_and_the_run_goes_on() -> None:
    faults = {"seed": 1, "start_s": 0.2, "duplicate_rate": 0.05}
    summary = run(1.0, {"faults": faults})
    assert summary.error is None and summary.stop_reason == "duration reached"
    assert summary.repeated_frames > 10 and summary.samples_lost == 0


def test_lost_replies_are_polled_for_and_counted_on_the_local_clock() -> None:
    faults = {"seed": 2, "start_s": 0.2, "drop_rate": 0.03}
    summary = run(1.0, {"faults": faults}, clock="local", feedback_wait_s=None)
    assert summary.error is None and summary.stop_reason == "duration reached"
    assert 5 < summary.samples_lost < 100 and summary.invalid_frames == 0
    # the motor held its command over each lost sample, as the observer inferred
    assert summary.torque_inferred_samples == summary.samples_lost
    clean = run(1.0, clock="local", feedback_wait_s=None)
    assert clean.samples_lost == 0
    assert summary.rms_tracking_error == pytest.approx(clean.rms_tracking_error, rel=0.05)


def test_a_motor_in_fault_stops_the_run_by_its_error_code() -> None:
    summary = run(
        1.0, {"faults": {"start_s": 0.3, "drive_fault": True}, "mit": {"preset": "ak80-9", "fault_code": 7}}
    )
    assert summary.error == "the drive reports a fault: error code 7 (motor lock-up)"
    assert summary.zero_torque == "zero torque delivered and acknowledged (axis0 Fault)"
    assert summary.ticks < 400


def test_an_encoder_jump_stops_the_run() -> None:
    summary = run(1.0, {"faults": {"start_s": 0.3, "glitch_counts": 20000}})
    assert summary.error is not None and "encoder jumped" in summary.error and summary.ticks < 400
    assert summary.zero_torque.startswith("zero torque delivered and acknowledged")


@pytest.mark.parametrize(
    "firmware",
    [
        {"preset": "ak80-9-v2"},  # DFKI's V2 firmware: 6 bytes
        {"preset": "ak80-9", "reply_length": 6},
        {"firmware": "katz", "p_max": 12.5, "v_max": 65.0, "t_max": 18.0},  # 7 bytes, the bus voltage
        {"preset": "ak80-9", "reply_on": "motor"},  # some CubeMars firmware: on the motor's own id
        {"preset": "AK80-9", "temperature_offset": 0},
    ],
)
def test_each_firmware_variant_runs_against_the_motor_set_up_as_it(firmware: dict[str, Any]) -> None:
    summary = run(1.0, {"mit": firmware}, mit=firmware)
    assert summary.error is None and summary.invalid_frames == 0 and summary.ticks == 1000


def test_a_reply_of_another_length_than_the_firmwares_is_refused_by_name() -> None:
    with pytest.raises(SafetyFault, match=r"within 0.5 s \(1 of its frames refused, the last: MIT_Reply "):
        run(0.5, {"mit": {"preset": "ak80-9", "reply_length": 6}}, enable_timeout_s=0.5)
    with pytest.raises(
        SafetyFault, match=r"length 6, expected 8 \(mit.reply_length, as the motor's firmware"
    ):
        run(0.5, {"mit": {"preset": "ak80-9", "reply_length": 6}}, enable_timeout_s=0.5)


def profile() -> MitProfile:
    settings = from_mapping(DriveSettings, {**MIT}, "mit.yaml")
    made = settings.make_profile(1)
    assert isinstance(made, MitProfile)
    return made


def reply(
    codec: MitCodec, position: float, motor: int = 1, torque: float = 0.0, stamp: float = 0.0
) -> can.Message:
    data = bytearray(codec.reply(position, 0.0, torque))
    data[0] = motor
    return can.Message(arbitration_id=0, data=bytes(data), is_extended_id=False, timestamp=stamp)


def test_replies_are_judged_one_to_each_frame() -> None:
    p = profile()
    with pytest.raises(FrameError, match="no frame asked for"):  # nothing sent yet
        p.handle(reply(p.codec, 0.1))
    p.startup()
    first = p.handle(reply(p.codec, 0.1))
    assert first is not None and first.sample == 0 and first.state is not None
    assert first.state.state == "Enabled"
    with pytest.raises(FrameError, match="no frame asked for") as repeated:
        p.handle(reply(p.codec, 0.1))
    assert repeated.value.repeated
    assert p.handle(reply(p.codec, 0.1, motor=2)) is None  # another motor's, on the same master id
    p.command(p.quantize(1.0), 0)
    second = p.handle(reply(p.codec, 0.2))
    assert second is not None and second.sample == 1 and second.state is not None
    # its torque, with the command the motor held over its sample: the one before frame 1
    assert second.state.applied_torque == p.quantize(0.0) and second.state.commanded == 0.0
    p.command(p.quantize(2.0), 1)
    third = p.handle(reply(p.codec, 0.2))
    assert third is not None and third.state is not None and third.state.commanded == p.quantize(1.0)
    with pytest.raises(FrameError, match="end of its range"):
        p.command(1.0, 2)
        p.handle(reply(p.codec, 20.0))
    with pytest.raises(FrameError, match="length 7, expected 8"):
        p.handle(can.Message(arbitration_id=0, data=bytes([1, 0, 0, 0, 0, 0, 0]), is_extended_id=False))


def test_a_poll_writes_off_the_reply_still_owed() -> None:
    p = profile()
    p.startup()
    p.handle(reply(p.codec, 0.1))
    one = p.quantize(1.0)
    p.command(one, 0)  # frame 1: its reply never comes
    p.poll()  # frame 2
    # frame 2's reply: the torque of frame 1's command, which frame 1's own could not report
    polled = p.handle(reply(p.codec, 0.2, torque=one))
    assert polled is not None and polled.sample == 2  # the loop counts sample 1 lost
    # frame 1's after all, later than the poll's: passed over, counted late; one more is refused
    late = p.late
    assert p.handle(reply(p.codec, 0.2)) is None and p.late == late + 1
    with pytest.raises(FrameError, match="no frame asked for"):
        p.handle(reply(p.codec, 0.2))


def test_replies_a_host_held_back_are_placed_in_order_by_the_torque_they_report() -> None:
    """A command, then two polls before any reply came (a round trip longer than a period,
    or a host late to read): the three replies come at once.  The first reports the torque
    held before the command, so it is the command's, not the last poll's, and the others
    follow it, in order; none is refused (each frame is answered once)."""
    p = profile()
    p.startup()
    p.handle(reply(p.codec, 0.1))
    one = p.quantize(1.0)
    p.command(one, 0)  # frame 1
    p.poll()  # frame 2
    p.poll()  # frame 3
    samples = [p.handle(reply(p.codec, 0.1 + 0.01 * k, torque=t)) for k, t in enumerate((0.0, one, one))]
    assert [s.sample if s is not None else None for s in samples] == [1, 2, 3]
    assert [s.state.commanded if s and s.state else None for s in samples] == [0.0, one, one]


def test_a_reply_stamped_before_the_poll_went_out_is_the_earlier_frames() -> None:
    """Where the torques cannot tell (the same command throughout), the stamps do: a reply
    the bus received before the poll was sent is the reply still owed, however late this
    process read it; the poll's own follows it."""
    p = profile()
    p.startup()
    p.stamp(10.0)
    p.handle(reply(p.codec, 0.1, stamp=10.0003))  # a round trip of 0.3 ms: the stamps are ours
    p.command(p.quantize(0.0), 0)  # frame 1
    p.stamp(10.002)
    p.poll()  # frame 2, as no reply came in its period
    p.stamp(10.004)
    owed = p.handle(reply(p.codec, 0.2, stamp=10.0025))
    polled = p.handle(reply(p.codec, 0.2, stamp=10.0043))
    assert owed is not None and owed.sample == 1 and polled is not None and polled.sample == 2


@pytest.mark.parametrize(
    ("keys", "said"),
    [
        ({"profile": "mit", "node_id": 1}, "mit: expected a preset"),
        ({**MIT, "node_id": 0}, "node_id: expected a number from 1 to 127 for profile mit"),
        ({**MIT, "clock": "drive"}, "clock: a mit drive replies at once"),
        ({**MIT, "mit": {"preset": "ak80-9", "reply_id": 1}}, "reply_id 1 is the motor's own id"),
        (
            {**MIT, "mit": {"preset": "ak80-99"}},
            "mit.preset: expected one of docs/protocols.md's 26",
        ),
        ({**MIT, "mit": {"preset": "dm-j4310", "reply_length": 7}}, "reply_length 7: expected 8 for Damiao"),
        ({**MIT, "mit": {"preset": "ak80-9", "firmware": "mini"}}, "mit.firmware: expected "),
    ],
)
def test_bad_mit_settings_are_refused_in_one_line(keys: dict[str, Any], said: str) -> None:
    with pytest.raises(ConfigError, match=said) as refused:
        from_mapping(DriveSettings, keys, "mit.yaml")
    assert str(refused.value).startswith("mit.yaml: ") and "\n" not in str(refused.value)


def test_a_torque_limit_beyond_t_max_is_refused() -> None:
    with pytest.raises(ConfigError, match="beyond the motor's T_MAX of 18 N m"):
        run(0.1, controller={"torque_limit": 20.0})


def test_the_clock_is_local_by_default_and_ranges_override_the_preset() -> None:
    settings = from_mapping(DriveSettings, {**MIT, "mit": {"preset": "ak80-9", "t_max": 9.0}}, "mit.yaml")
    assert settings.clock == "local"
    assert settings.mit.ranges() == PRESETS["ak80-9"].ranges._replace(t_max=9.0)


def test_the_motors_own_speed_is_logged_and_shown_beside_the_estimate(tmp_path: Path) -> None:
    """The reply's velocity reaches the log's series and the monitor's view, at its 12-bit
    step over ±V_MAX; the law never reads it (the replay equals the run without it)."""
    log = tmp_path / "mit.blf"
    run(1.0, log=log)
    series = api.read_log(log)
    assert series.drive_index.size == series.index.size  # one with each position
    step = 100 / 4095  # ±50 rad/s over 12 bits
    assert abs(series.drive_speed[0] - 0.5) <= step  # the emulator starts at 0.5 rad/s
    view, said = monitor_view(MIT, log)
    assert "speed" in said and "torque" in said and "temperature 30 deg C" in said
    assert view.refused == 0 and view.state == "Disabled"  # it saw the stop's exit


def test_a_reply_later_than_the_next_tick_is_told_by_its_time_from_the_polls_own() -> None:
    """A reply comes no sooner after its frame than the shortest round trip seen: one that
    comes sooner after a poll is the frame's before, late, and takes its own place; a reply
    that is lost leaves its sample out."""
    p = profile()
    t = 100.0

    def frame_then_reply(make: Any, latency: float | None) -> Any:
        nonlocal t
        t += 0.002  # a tick at 500 Hz
        make()
        p.stamp(t)
        if latency is None:
            return None
        msg = reply(p.codec, 0.1)
        msg.timestamp = t + latency
        return p.handle(msg)

    frame_then_reply(p.startup, 0.0003)
    for k in range(20):  # the round trip: 0.3 ms, seen 20 times
        assert frame_then_reply(lambda k=k: p.command(0.5, k), 0.0003).sample == k + 1
    # frame 21's reply comes 2.1 ms late: after the poll of frame 22
    assert frame_then_reply(lambda: p.command(0.5, 20), None) is None
    assert frame_then_reply(p.poll, None) is None
    late = reply(p.codec, 0.1)
    late.timestamp = t + 0.0001  # sooner after the poll than any round trip
    assert p.handle(late).sample == 21 and p.late == 1
    own = reply(p.codec, 0.1)
    own.timestamp = t + 0.0003
    assert p.handle(own).sample == 22  # the poll's own, not refused
    # frame 23's reply is lost: the poll's reply, on time, is the poll's
    assert frame_then_reply(lambda: p.command(0.5, 22), None) is None
    assert frame_then_reply(p.poll, 0.0003).sample == 24 and p.late == 1


def test_a_motor_that_leaves_motor_mode_by_itself_stops_the_run_by_its_torque() -> None:
    """The reply has no mode: a motor that stops obeying says so by its error code where it
    has one, else by the torque it reports against the command it should hold."""
    summary = run(1.0, {"faults": {"start_s": 0.5, "drive_disable": True}})
    assert summary.error is not None
    assert summary.error.startswith(
        "the drive stopped applying its commands: it reports 0.004396 N m for a command"
    )
    assert 500 <= summary.ticks <= 510


def test_a_can_timeout_of_one_period_zeroes_the_command_after_a_poll_and_the_run_stops_on_it() -> None:
    """Katz firmware's CAN timeout zeroes the command and stays in motor mode, no error
    code, and a special frame does not reset it: with a timeout of one period, the poll
    after a lost reply lets it expire.  The emulated motor does the same, and the replies'
    torque tells it."""
    lossy = {"watchdog_ms": 1.0, "faults": {"start_s": 0.3, "drop_rate": 0.05, "seed": 3}}
    local = {"clock": "local", "feedback_wait_s": None}
    summary = run(1.0, lossy, **local)
    assert summary.error is not None and "stopped applying its commands" in summary.error
    assert 300 < summary.ticks < 500
    # within the band, the same run goes on: the band is the tolerance, named in the settings
    wide = run(1.0, lossy, mit={"preset": "ak80-9", "torque_band": 18.0}, **local)
    assert wide.error is None and wide.ticks + wide.periods_skipped == 1000 and wide.samples_lost > 10


def test_set_zero_leaves_motor_mode_sets_the_zero_and_waits_out_the_flash_write() -> None:
    p = MitProfile(MitCodec(1, PRESETS["ak80-9"].ranges), set_zero=True, zero_wait_s=1.5)
    codec = p.codec
    assert p.startup() == [
        (1, codec.special(EXIT)),
        (1, codec.special(ZERO)),
    ]  # zeroed outside motor mode only
    assert p.startup_wait_s == 1.5 and "1.5 s (mit.zero_wait_s)" in p.startup_wait_for
    assert p.startup_after() == [(1, codec.special(ENTER))]
    assert (
        MitProfile(codec).startup() == [(1, codec.special(ENTER))] and MitProfile(codec).startup_wait_s == 0
    )


def special(code: int) -> can.Message:
    return can.Message(
        arbitration_id=1, data=MitCodec(1, PRESETS["ak80-9"].ranges).special(code), is_extended_id=False
    )


def test_the_emulated_motor_zeroes_outside_motor_mode_only_and_is_silent_while_it_writes() -> None:
    bus = mit_motor({"preset": "ak80-9", "zero_silence_ms": 50.0}, initial_position=1.0)
    try:
        side = bus.nodes[0].side
        t = [100.0]
        side.now = lambda: t[0]  # the motor's clock, stepped by hand
        bus.send(special(ENTER))
        bus.send(special(ZERO))  # in motor mode: ignored, answered
        assert side.zeros_ignored == 1 and side.zeros == 0 and len(list(iter(lambda: bus.recv(0), None))) == 2
        bus.send(special(EXIT))
        bus.send(special(ZERO))  # taken; its reply at once, then silence
        assert side.zeros == 1 and len(list(iter(lambda: bus.recv(0), None))) == 2
        t[0] += 0.049
        bus.send(special(ENTER))  # lost in the flash write
        assert bus.recv(0) is None and bus.nodes[0].state == "Disabled"
        t[0] += 0.002
        bus.send(special(ENTER))
        reply = MitCodec(1, PRESETS["ak80-9"].ranges).decode_reply(bus.recv(0).data)
        assert bus.nodes[0].state == "Enabled" and abs(reply.position) < 1e-3  # 1 rad from the zero set
    finally:
        bus.shutdown()


def test_a_run_with_set_zero_waits_out_the_silence_and_starts_at_zero(tmp_path: Path) -> None:
    motor = {"initial_position": 1.0, "mit": {"preset": "ak80-9", "zero_silence_ms": 200.0}}
    log = tmp_path / "zero.blf"
    summary = run(0.2, motor, log=log, mit={"preset": "ak80-9", "set_zero": True, "zero_wait_s": 0.3})
    assert summary.error is None and summary.ticks == 200
    assert abs(api.read_log(log).position[0]) < 0.01  # where it stood is its zero
    # a wait shorter than the silence: the enter frame is lost in it, and the start-up says why
    said = r"its enter frame came while it wrote its zero\? mit.zero_wait_s is 0.05 s"
    with pytest.raises(SafetyFault, match=said):
        run(0.2, motor, mit={"preset": "ak80-9", "set_zero": True, "zero_wait_s": 0.05}, enable_timeout_s=0.3)


def test_cubemars_writes_the_temperature_plus_40_and_the_offset_is_a_setting() -> None:
    ranges = PRESETS["ak80-9"].ranges
    cubemars = MitCodec(1, ranges)
    assert cubemars.reply(0.0, 0.0, 0.0, temperature=30.0)[6] == 70
    assert cubemars.decode_reply(cubemars.reply(0.0, 0.0, 0.0, temperature=30.0)).temperature == 30.0
    raw = from_mapping(DriveSettings, {**MIT, "mit": {"preset": "ak80-9", "temperature_offset": 0}}, "m.yaml")
    assert raw.mit.codec(1).reply(0.0, 0.0, 0.0, temperature=30.0)[6] == 30


def test_katz_firmwares_bus_voltage_reaches_the_monitor(tmp_path: Path) -> None:
    katz = {"firmware": "katz", "p_max": 12.5, "v_max": 65.0, "t_max": 18.0}
    log = tmp_path / "katz.blf"
    run(0.3, {"mit": {**katz, "voltage": 31.5}}, log=log, mit=katz)
    _, said = monitor_view({**MIT, "mit": katz}, log)
    assert "voltage 31.53 V" in said and "temperature" not in said  # 8 bits over 0-40 V: 0.16 V a step


def test_a_run_with_replies_on_the_motors_own_id_replays_from_its_log(tmp_path: Path) -> None:
    """Commands and replies share the motor's id: the log's direction tells them apart."""
    shared = {"preset": "ak80-9", "reply_on": "motor"}
    log = tmp_path / "shared.blf"
    summary = run(1.5, {"mit": shared}, log=log, mit=shared)
    assert summary.error is None and summary.ticks == 1500
    report = tune(log, None, None, None, None, progress=False)  # the run's settings, beside its log
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0
    assert (online["theta1_hat"], online["theta2_hat"]) == (summary.theta1_hat, summary.theta2_hat)
