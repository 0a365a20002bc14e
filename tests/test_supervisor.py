"""The pure pieces of the loop's trust: the supervisor's judgements and the torque record."""

from __future__ import annotations

import math

import pytest

from drive.core.timeline import NO_COMMAND, AppliedTorques, ForeignCommand
from drive.errors import FrameError, SafetyFault
from drive.runtime.supervisor import Supervisor


def supervisor() -> Supervisor:
    return Supervisor(max_speed=200.0, dt=1e-3, max_gap=50, e2e_window=16, e2e_max_errors=4)


def test_applied_torque_is_ours_saturated_foreign_or_over_the_limit() -> None:
    sup = supervisor()
    sup.applied("axis0", 5.0, 5.0, limit=20.0, resolution=1e-4)  # ours
    sup.applied("axis0", 5.0, 2.0, limit=20.0, resolution=1e-4)  # clamped by the drive
    assert sup.counts.saturation_reports == 1
    assert sup.counts.last_saturation == "the drive applied 2 N m for a command of 5"
    with pytest.raises(SafetyFault, match="applied torque is not ours"):
        sup.applied("axis0", 5.0, 6.0, limit=20.0, resolution=1e-4)  # more than commanded
    with pytest.raises(SafetyFault, match="applied torque is not ours"):
        sup.applied("axis0", 5.0, -1.0, limit=20.0, resolution=1e-4)  # the other sign
    with pytest.raises(SafetyFault, match="beyond the torque limit 20 N m"):
        sup.applied("axis0", 20.0, 80.0, limit=20.0, resolution=1e-4)


def test_a_measurement_on_its_way_between_two_commands_is_ours_and_beyond_them_is_not() -> None:
    """A drive whose reported torque lags a step (MIT mode's filtered current, two frames
    close together) may report anything from the command before to the one it holds."""
    sup = supervisor()
    band = 0.1
    for applied in (-2.0, -0.7, 1.0, 1.0 + 1.9 * band):  # the ends, between, within the band
        sup.applied("axis0", 1.0, applied, 20.0, 1e-3, band, clamps=False, settling_from=-2.0)
    with pytest.raises(SafetyFault, match="applied torque is not ours"):  # beyond the newer
        sup.applied("axis0", 1.0, 1.5, 20.0, 1e-3, band, clamps=False, settling_from=-2.0)
    with pytest.raises(SafetyFault, match="applied torque is not ours"):  # beyond the older
        sup.applied("axis0", 1.0, -2.5, 20.0, 1e-3, band, clamps=False, settling_from=-2.0)
    with pytest.raises(SafetyFault, match="stopped applying its commands"):  # without the one before
        sup.applied("axis0", 1.0, -0.0, 20.0, 1e-3, band, clamps=False)


def test_e2e_window_of_a_stream_ends_the_run() -> None:
    sup = supervisor()
    for _ in range(4):
        sup.refused("axis0", 0x102, "EncoderFeedback", FrameError("EncoderFeedback: CRC mismatch"))
    sup.refused("axis0", 0x102, "EncoderFeedback", FrameError("repeat", repeated=True))  # not an error
    assert sup.counts.invalid_frames == 4 and sup.counts.repeated_frames == 1
    with pytest.raises(SafetyFault, match="5 of the last 16 frames failed their checks"):
        sup.refused("axis0", 0x102, "EncoderFeedback", FrameError("EncoderFeedback: CRC mismatch"))


def test_drive_state_gaps_and_jumps() -> None:
    from drive.protocol.profile import State

    sup = supervisor()
    sup.state("axis0", State("Disabled"))  # before the run: expected
    sup.running = True
    with pytest.raises(SafetyFault, match="left Enabled during the run: it reports Disabled"):
        sup.state("axis0", State("Disabled"))
    sup.position("axis0", 3, 0.5)  # 0.5 rad in 3 ms is under 200 rad/s
    with pytest.raises(SafetyFault, match="encoder jumped"):
        sup.position("axis0", 1, 0.5)
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 51 drive samples"):
        sup.position("axis0", 51, 0.0)
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 60 drive samples"):
        sup.silent_since("axis0", 100, 160)


def test_a_gap_the_bus_saw_pass_is_silence_one_it_did_not_is_a_jump() -> None:
    sup = supervisor()  # 1 kHz, a timeout of 50 samples
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 1000 drive samples"):
        sup.position("axis0", 1000, 0.0, bus_s=0.999)  # a second of silence, as the bus saw
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 1000 drive samples"):
        sup.position("axis0", 1000, 0.0, bus_s=0.951)  # within the timeout of the claim
    with pytest.raises(SafetyFault, match=r"a position 1000 drive samples \(1000 ms\) .* came 1\.0 ms"):
        sup.position("axis0", 1000, 0.0, bus_s=0.001)
    with pytest.raises(SafetyFault, match=r"a status 300 drive samples .* a sample count that jumped"):
        sup.silent_since("axis0", 100, 400, bus_s=0.002)
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 300 drive samples"):
        sup.silent_since("axis0", 100, 400, bus_s=None)  # no time known: silence, as before
    lockstep = Supervisor(200.0, 1e-3, 50, drive_time_is_wall_time=False)  # a peer at its own pace
    with pytest.raises(SafetyFault, match="no valid encoder feedback for 51 drive samples"):
        lockstep.silent_since("axis0", 100, 151, bus_s=0.001)  # 51 samples in 1 ms: lockstep's pace


def test_torque_record_reports_inference_and_foreign_commands() -> None:
    t = AppliedTorques(hold=2)
    t.command(10, 1.5)
    t.report(10, 0)  # the answer to 10 over [10, 11]
    t.report(11, 1)  # held over [11, 12]: feedback 11's answer never came
    assert t.torque_sum(10, 12) == 3.0 and t.inferred == 0
    assert t.held(12) == 0.0  # no report: 10 is two samples old, the drive zeroes it
    assert t.held(13) == 0.0 and t.inferred == 2
    t.report(13, NO_COMMAND)
    assert t.reported(13) == 0.0
    with pytest.raises(ForeignCommand, match="answering sample 12, which this controller did not send"):
        t.report(12, 0)
    hold_forever = AppliedTorques(hold=None)
    hold_forever.command(10, 2.0)
    assert hold_forever.held(40) == 2.0  # an ODrive holds its last setpoint


def test_positions_found_at_once_are_named_by_who_held_them() -> None:
    sup = supervisor()
    sup.behind("axis0", 50, ours=True)  # within the timeout: nothing to say
    with pytest.raises(
        SafetyFault, match=r"the controller fell 73 samples behind the drive .* a stall of its own"
    ):
        sup.behind("axis0", 73, ours=True)
    with pytest.raises(
        SafetyFault, match=r"73 drive samples of encoder feedback came at once, late .* the drive, a"
    ):
        sup.behind("axis0", 73, ours=False)


def test_a_slow_drive_is_slow_by_the_median_and_the_mean_alike() -> None:
    sup = supervisor()  # 1 kHz
    ms = 1_000_000
    steady = [k * ms for k in range(8)]
    sup.cadence("axis0", steady, 1e-3, "advice")  # every 1 ms: nothing to say
    stalled = [*range(0, 4 * ms, ms), 30 * ms, *range(30 * ms, 33 * ms, ms)]  # a 26 ms stall, a burst
    sup.cadence("axis0", stalled, 1e-3, "advice")  # the mean is long, the median is not
    bunched = [0, 10 * ms, 20 * ms, 20 * ms, 20 * ms, 50 * ms, 60 * ms, 70 * ms]  # a 10 ms drive, bunched
    with pytest.raises(SafetyFault, match=r"every 10\.0 ms .* where 10 passed: advice, or set rate_hz = 100"):
        sup.cadence("axis0", bunched, 1e-3, "advice")


def test_a_measured_torque_strays_within_its_band_a_second_senders_does_not() -> None:
    """Noise of a third of the band, 20 000 samples: never a stop.  A torque half a band
    and more beyond the commands: stopped once the window's mean holds it.  A drive that
    clamps (less, the same sign) is saturation, however long."""
    import random

    from drive.runtime.supervisor import DRIFT_WINDOW

    rng = random.Random(2)
    band = 0.1
    sup = supervisor()
    for k in range(20_000):
        expected = 3.0 * math.sin(k * 1e-3)
        sup.applied("axis0", expected, expected + rng.gauss(0.0, band / 3), 20.0, 1e-3, band)
    assert sup.counts.saturation_reports == 0
    for k in range(DRIFT_WINDOW * 4):
        try:
            sup.applied("axis0", 1.0, 1.0 + 0.6 * band + rng.gauss(0.0, band / 3), 20.0, 1e-3, band)
        except SafetyFault as fault:
            assert "on average beyond the commands" in str(fault)
            assert k < DRIFT_WINDOW
            break
    else:
        raise AssertionError("a torque 0.6 band beyond ours was never judged another's")
    with pytest.raises(SafetyFault, match=r"applied torque is not ours: the drive applied 1\.3 N m"):
        sup.applied("axis0", 1.0, 1.0 + 3 * band, 20.0, 1e-3, band)  # beyond twice the band at once
    clamped = supervisor()
    for _ in range(DRIFT_WINDOW * 4):
        clamped.applied("axis0", 5.0, 4.0 + rng.gauss(0.0, band / 3), 20.0, 1e-3, band)
    assert clamped.counts.saturation_reports > 0
