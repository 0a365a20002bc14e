"""Drive time without a counter: the cadence of a stream, and SYNCs counted."""

from __future__ import annotations

import random

import can
import pytest

from drive.errors import FrameError
from drive.protocol.drivetime import PACE_FRAMES, Cadence, SyncGrid
from drive.protocol.profile import Position
from drive.protocol.profiles.odrive import ODriveProfile

DT = 1e-3


def arrivals(n: int, jitter: float = 0.0, drift_ppm: float = 0.0, seed: int = 1) -> list[tuple[int, float]]:
    """(true sample, receive time) of a stream sent every DT on a clock ``drift_ppm`` off,
    each delayed by up to ``jitter`` periods (a bus and a host never deliver early)."""
    rng = random.Random(seed)
    period = DT * (1 + drift_ppm * 1e-6)
    return [(k, 1000.0 + k * period + rng.uniform(0.0, jitter) * DT) for k in range(n)]


def placed(cadence: Cadence, stream: list[tuple[int, float]]) -> list[int]:
    return [cadence.place(t) for _, t in stream]


def test_a_lost_frame_counts_two_samples_and_the_next_is_its_own() -> None:
    stream = arrivals(3000, jitter=0.5, drift_ppm=200.0)
    lost = set(random.Random(2).sample(range(100, 3000), 60))  # 2 %
    kept = [(k, t) for k, t in stream if k not in lost]
    samples = placed(Cadence(DT), kept)
    offset = samples[0] - kept[0][0]
    assert [s - offset for s in samples] == [k for k, _ in kept]  # every frame at its own sample


@pytest.mark.parametrize("drift_ppm", [-2000.0, 2000.0])
def test_drift_is_tracked_and_frames_late_by_most_of_a_period_keep_their_sample(drift_ppm: float) -> None:
    cadence = Cadence(DT)
    stream = arrivals(20000, jitter=0.6, drift_ppm=drift_ppm)  # 40 periods of drift over the run
    samples = placed(cadence, stream)
    assert samples == list(range(20000))
    assert cadence.period == pytest.approx(DT * (1 + drift_ppm * 1e-6), rel=2e-4)


def test_a_frame_later_than_the_tolerance_takes_the_next_slot() -> None:
    stream = arrivals(100)
    stream[50] = (50, stream[50][1] + 0.9 * DT)  # later than LATE: it cannot be told from a loss
    cadence = Cadence(DT)
    samples = placed(cadence, stream)
    assert samples[50] == 51 and samples[51] == 51  # the next frame comes within that slot: dropped
    assert samples[52:] == list(range(52, 100))


def test_a_frame_read_late_keeps_its_receive_time_and_its_sample() -> None:
    """The host held frames (a stall of the reading program): their receive timestamps
    still say when each came, so a burst read at once is placed sample by sample."""
    stream = arrivals(200, jitter=0.1)
    read_order = stream[:100] + stream[100:150]  # 50 frames read together after a stall
    assert placed(Cadence(DT), read_order) == list(range(150))


def test_until_the_pace_is_the_periods_each_frame_counts_one_sample() -> None:
    """A lockstep peer answers at the programs' pace (here 20x the wall clock's): its
    frames are counted, never spread over slots of the wall clock."""
    fast = [(k, k * DT / 20) for k in range(100)]
    cadence = Cadence(DT)
    assert placed(cadence, fast) == list(range(100))
    assert not cadence.engaged
    declared = Cadence(DT, wall_time=False)
    assert placed(declared, arrivals(100)) == list(range(100)) and not declared.engaged


def test_the_cadence_engages_after_its_first_frames() -> None:
    cadence = Cadence(DT)
    stream = [(k, t) for k, t in arrivals(30) if k != PACE_FRAMES + 5]
    samples = placed(cadence, stream)
    assert cadence.engaged
    assert samples[-1] == 29  # the frame lost after engaging counted as a gap


def test_sync_grid_places_each_frame_at_the_newest_sync_before_it() -> None:
    grid = SyncGrid()
    assert grid.place(0.5) == 0  # before any SYNC
    for k in range(1, 6):
        grid.synced(float(k))
    assert [grid.place(t) for t in (1.0, 1.4, 2.9, 5.2)] == [1, 1, 2, 5]
    assert grid.place(3.2) == 3  # an answer read after later SYNCs went out is still SYNC 3's


def estimate(t: float, data: bytes = bytes(8), node: int = 0) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=(node << 5) | 0x09, data=data, is_extended_id=False)


def test_odrive_positions_carry_the_cadences_sample_and_a_second_frame_in_a_slot_is_dropped() -> None:
    profile = ODriveProfile(0, period_s=DT)
    samples = []
    for k, t in arrivals(40, jitter=0.2):
        if k == 30:
            continue  # lost
        event = profile.handle(estimate(t))
        assert isinstance(event, Position) and event.sample is not None
        samples.append(event.sample)
    assert samples == [k for k in range(40) if k != 30]
    t_last = arrivals(40, jitter=0.2)[-1][1]
    with pytest.raises(FrameError, match="a repetition") as repeated:
        profile.handle(estimate(t_last + 0.1 * DT))
    assert repeated.value.repeated
    with pytest.raises(FrameError, match="the one before came late, or another sender") as other:
        profile.handle(estimate(t_last + 0.2 * DT, bytes([1] * 8)))
    assert other.value.repeated  # dropped, not an error: a late frame looks the same
