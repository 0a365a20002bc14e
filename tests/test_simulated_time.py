"""The loop, its clocks, its sequencer and its port in simulated time: no thread, no
sleep, each timing rule by its own test, to the nanosecond."""

from __future__ import annotations

import can
import pytest

from drive.base.timesource import SimulatedTime
from drive.errors import SafetyFault
from drive.protocol.codec import Codec
from drive.runtime import sequencer
from drive.runtime.clocks import DriveClock, LocalClock
from drive.runtime.loop import ControlLoop
from drive.runtime.port import BusFault, Port
from drive.runtime.run import make_axes, make_loop
from drive.settings.controller import load_settings
from tests.simbus import ODriveOnTime, SimulatedBus

MS = 1_000_000


def odrive_loop(
    time: SimulatedTime | None = None, **overrides: object
) -> tuple[ControlLoop, SimulatedBus, ODriveOnTime, SimulatedTime]:
    clock = SimulatedTime() if time is None else time
    bus = SimulatedBus(clock)
    drive = ODriveOnTime(bus)
    settings = load_settings(None, {"profile": "odrive", "telemetry_every": 0, **overrides})
    axes = make_axes(settings)
    return make_loop(settings, bus, axes, clock=clock), bus, drive, clock


def test_the_run_starts_once_the_drive_says_closed_loop_and_its_positions_are_timed() -> None:
    loop, _, _, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    assert loop.supervisor.running
    # the heartbeat at 50 ms says CLOSED_LOOP_CONTROL; then eight positions are timed, the
    # one of 50 ms (behind the heartbeat) to that of 57 ms, which is the run's first
    assert clock.now_ns == 57 * MS
    assert loop.axes[0].sample is not None


def test_enable_times_out_at_its_deadline_naming_the_state() -> None:
    loop, _, drive, clock = odrive_loop()
    drive.obeys = False
    with pytest.raises(SafetyFault, match=r"did not report Enabled within 2 s"):
        sequencer.enable(loop, timeout_s=2.0)
    assert clock.now_ns == 2000 * MS


def test_a_drive_sending_every_10_ms_is_named_before_the_run() -> None:
    loop, _, drive, _ = odrive_loop()
    drive.period_ns = 10 * MS
    with pytest.raises(SafetyFault, match=r"the drive sends a position every 10.0 ms and rate_hz = 1000"):
        sequencer.enable(loop, timeout_s=2.0)
    assert loop.axes[0].profile.cadence.engaged is False  # type: ignore[attr-defined]


def test_drive_clock_ticks_per_position_and_stops_after_exactly_the_feedback_timeout() -> None:
    loop, _, drive, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    drive.silent_from = 300 * MS
    with pytest.raises(SafetyFault, match=r"no valid encoder feedback for 50 ms \(50 ticks\)"):
        DriveClock(1e-3, 50, 2.0).run(loop, None)
    # the last position came at 299 ms: the wait for the next ran its 50 ms from the tick
    assert clock.now_ns == 299 * MS + 50 * MS
    assert loop.stats.ticks == 299 - 57 + 1  # the run's first position, then one a millisecond
    assert loop.stats.jitter_ns.summary_us()["max"] == 0.0  # every position on its millisecond


def test_a_lost_position_counts_two_samples_in_simulated_real_time() -> None:
    loop, _, drive, _ = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    drive.lose = {200 * MS}
    DriveClock(1e-3, 50, 2.0).run(loop, 150)
    axis = loop.axes[0]
    assert axis.samples_lost == 1 and loop.stats.ticks == 150


def test_local_clock_wakes_on_its_deadlines_and_stops_a_silent_axis() -> None:
    loop, _, drive, clock = odrive_loop(clock="local")
    sequencer.enable(loop, timeout_s=2.0)
    drive.silent_from = 200 * MS
    with pytest.raises(SafetyFault, match=r"no valid encoder feedback for 51 ticks"):
        LocalClock(1e-3, 50, 2.0).run(loop, None)
    assert loop.stats.jitter_ns.summary_us()["max"] == 0.0
    # a tick every millisecond from 57 ms; silent from 200 ms, the 51st silent tick stops
    assert clock.now_ns == 250 * MS and loop.stats.ticks == 250 - 57


class _HeldOnce(SimulatedTime):
    """Simulated time in which the host holds the process up once, for ``held_ns``, on
    waking from its ``at``-th sleep."""

    def __init__(self, at: int, held_ns: int) -> None:
        super().__init__()
        self.at, self.held_ns, self.calls = at, held_ns, 0

    def sleep_until(self, deadline_ns: int) -> int:
        self.calls += 1
        woke = super().sleep_until(deadline_ns)
        if self.calls == self.at:
            self.advance(self.held_ns)
        return woke + (self.held_ns if self.calls == self.at else 0)


def test_local_clock_skips_the_periods_a_stall_took_instead_of_ticking_in_a_burst() -> None:
    """Held up 5.5 ms, the loop ticks once, late, then at the next deadline still ahead:
    ticks made up at once would send a drive that answers each frame frames faster than it
    answers, and give its sample a fraction of a period.  The run still ends on time."""
    time = _HeldOnce(at=10**9, held_ns=5_500_000)
    loop, _, _, clock = odrive_loop(time, clock="local")
    sequencer.enable(loop, timeout_s=2.0)
    start = clock.now_ns
    time.at = time.calls + 20
    LocalClock(1e-3, 50, 2.0).run(loop, 100)
    assert loop.stats.periods_skipped == 5 and loop.stats.ticks == 95 and loop.stats.stalls == 1
    assert clock.now_ns == start + 99 * MS  # the 100th deadline's tick, as without the stall


def test_the_port_stamps_what_it_trusts_and_keeps_stamps_in_order() -> None:
    clock = SimulatedTime()
    bus = SimulatedBus(clock)
    port = Port(bus, clock=clock)
    bus.at(5 * MS, 0x10, b"\x01", stamp=clock.epoch - 2.0)  # two seconds before the epoch: not trusted
    bus.at(6 * MS, 0x10, b"\x02")
    bus.at(7 * MS, 0x10, b"\x03", stamp=clock.epoch + 0.0055)  # older than the one before
    first = port.recv(1.0)
    assert first is not None and port.counts.untrusted_timestamps == 1
    assert first.timestamp == pytest.approx(clock.epoch + 0.005) and port.t_rx == 5 * MS
    second = port.recv(1.0)
    assert second is not None and port.t_rx == 6 * MS
    third = port.recv(1.0)
    assert third is not None and third.timestamp == second.timestamp  # kept in order
    assert port.t_rx == 6 * MS and port.t_read == 7 * MS
    assert port.recv(0.25) is None and clock.now_ns == 257 * MS


def test_a_refused_send_is_retried_after_its_wait_and_ten_given_up_in_a_row_stop() -> None:
    clock = SimulatedTime()
    bus = SimulatedBus(clock)
    port = Port(bus, clock=clock, retry_wait_s=1e-4)
    bus.refuse_sends = 2
    port.send(0x10, b"\x00")
    assert len(bus.sent) == 1 and port.counts.send_retries == 2 and clock.now_ns == 200_000
    bus.refuse_sends = 3 * 10
    for _ in range(9):
        port.send(0x10, b"\x00")
    assert port.counts.send_failures == 9
    with pytest.raises(BusFault, match=r"sending failed for 10 frames in a row, 3 tries each"):
        port.send(0x10, b"\x00")


def test_the_safe_stop_waits_for_the_drives_answer_in_drive_time() -> None:
    loop, bus, drive, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    before = clock.now_ns
    assert sequencer.safe_stop(loop) == sequencer.StopOutcome(
        True, True, "zero torque delivered and acknowledged (axis0 Disabled)"
    )
    idle = [m for m in bus.sent if drive.db.names.get(m.arbitration_id) == "Set_Axis_State"][-1]
    assert int(drive.db.decode("Set_Axis_State", idle.data)["Axis_Requested_State"]) == drive.db.idle
    # the next heartbeat (every 100 ms) says IDLE; the stop then logs what follows for 20 ms
    assert loop.axes[0].state == "Disabled"
    assert clock.now_ns - before <= 200 * MS
    assert isinstance(bus, can.BusABC)


def test_the_emulated_drive_samples_on_its_clock_and_stamps_each_frame_with_its_sample() -> None:
    from drive.settings.emulator import EmulatorSettings
    from emulator.drives.node import DriveNode

    clock = SimulatedTime()
    bus = SimulatedBus(clock)
    node = DriveNode(
        EmulatorSettings(mode="realtime", profile="odrive", duration_s=0.05), bus, Codec(), clock=clock
    )
    node.run()
    assert node.stats.steps == 50 and clock.now_ns == 50 * MS
    estimates = [m for m in bus.sent if m.arbitration_id == 0x009]
    stamps = [round((m.timestamp - clock.epoch) * 1e3, 6) for m in estimates]
    assert stamps == [float(k) for k in range(1, 51)]  # a frame a millisecond, on the millisecond


def test_a_safe_stop_the_drive_does_not_answer_says_so() -> None:
    loop, _, drive, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    drive.obeys = False
    before = clock.now_ns
    outcome = sequencer.safe_stop(loop)
    assert outcome == sequencer.StopOutcome(
        True, False, "zero torque sent, not acknowledged within 0.2 s by axis0"
    )
    assert clock.now_ns - before == 200 * MS


def test_a_safe_stop_the_bus_refuses_is_not_delivered_and_counted() -> None:
    loop, bus, _, _ = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    bus.refuse_sends = 100
    failures = loop.port.counts.send_failures
    outcome = sequencer.safe_stop(loop)
    assert not outcome.delivered and not outcome.acknowledged
    assert outcome.text.startswith("zero torque not delivered: ") and "Transmit buffer full" in outcome.text
    assert loop.port.counts.send_failures > failures


def test_a_safe_stop_on_a_closed_connection_names_it_and_counts_the_zero() -> None:
    loop, bus, _, _ = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    bus.broken = BrokenPipeError(32, "Broken pipe")  # the server closed the connection
    outcome = sequencer.safe_stop(loop)
    assert outcome.text.startswith("zero torque not delivered: sending ") and "Broken pipe" in outcome.text
    assert loop.port.counts.send_failures == 1


def test_a_silence_under_a_flood_of_a_lower_id_names_who_had_the_bus() -> None:
    loop, _, _, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    since = clock.now_ns
    clock.now_ns += 10 * MS
    flood = can.Message(arbitration_id=0x000, is_extended_id=False, data=bytes(8))
    for _ in range(700):  # 10 ms of 8-byte frames at 1 Mbit/s, nominal bits
        loop.handle(flood)
    said = loop.busiest(since)
    assert (
        said.startswith(": the bus is saturated by id 0x000, ")
        and "a lower id wins every arbitration" in said
    )
    clock.now_ns = since + 1000 * MS  # the same frames over a second since the position: a tenth
    assert loop.busiest(since) == ""
    assert loop.busiest(clock.now_ns - 10 * MS) == ""  # nor over its last 10 ms: counted since the position


def test_a_silence_under_a_flood_of_a_higher_id_says_ours_outrank_it() -> None:
    loop, _, _, clock = odrive_loop()
    sequencer.enable(loop, timeout_s=2.0)
    since = clock.now_ns
    clock.now_ns += 10 * MS
    flood = can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8))
    for _ in range(700):
        loop.handle(flood)
    said = loop.busiest(since)
    assert said.startswith(": the bus is saturated by id 0x7FF, "), said
    assert "a lower id wins" not in said and "outrank it" in said, said
