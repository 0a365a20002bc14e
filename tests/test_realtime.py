"""What the loop asks of the kernel for real time, and gives back."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from drive.base.realtime import RealtimeSetup


def _policies() -> dict[int, int]:
    return {int(tid): os.sched_getscheduler(int(tid)) for tid in os.listdir("/proc/self/task")}


def test_sched_fifo_reaches_every_thread_and_is_given_back() -> None:
    """A thread left at the default policy, preempted while it holds the GIL, holds up the
    loop as long: under two CPU hogs the examples stopped 2 runs in 40 so, with the loop's
    thread alone at SCHED_FIFO (scripts/examples_under_load.py)."""
    started, done = threading.Event(), threading.Event()

    def other() -> None:  # as the traffic log's writer: started before the loop asks
        started.set()
        done.wait(30)

    thread = threading.Thread(target=other, daemon=True)
    thread.start()
    started.wait(30)
    before = _policies()
    try:
        with RealtimeSetup(gc_freeze=False, fifo_priority=1) as rt:
            if rt.notes:
                pytest.skip(f"not permitted here: {rt.notes[0]}")
            during = _policies()
            assert thread.native_id in during
            assert set(during.values()) == {os.SCHED_FIFO}
        after = _policies()
        assert {tid: after[tid] for tid in before if tid in after} == before
    finally:
        done.set()
        thread.join(30)


def test_the_cpu_timer_slack_and_memory_lock_are_given_back() -> None:
    """A program that ran a loop pinned to one CPU stayed pinned after it, and so did every
    process it started: the suite's later real-time subprocesses ran on one core."""
    from drive.base.realtime import PR_GET_TIMERSLACK, _libc

    before = os.sched_getaffinity(0), _libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    cpu = min(before[0])
    with RealtimeSetup(gc_freeze=False, cpu=cpu, timer_slack_ns=1000, lock_memory=True) as rt:
        if rt.notes:
            pytest.skip(f"not permitted here: {rt.notes[0]}")
        assert os.sched_getaffinity(0) == {cpu}
        assert _libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == 1000
        assert "VmLck:\t       0 kB" not in Path("/proc/self/status").read_text()
    assert (os.sched_getaffinity(0), _libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)) == before
    assert "VmLck:\t       0 kB" in Path("/proc/self/status").read_text()


class _StalledHost:
    """Simulated time in which the host holds the process up for 150 ms at the drive's
    100th sample, as a loaded machine does now and then."""

    def __init__(self) -> None:
        from drive.base.timesource import SimulatedTime

        self.time = SimulatedTime()
        self.ns, self.wall = self.time.ns, self.time.wall
        self.calls = 0

    def sleep(self, seconds: float) -> None:
        self.time.sleep(seconds)

    def sleep_until(self, deadline_ns: int) -> int:
        self.calls += 1
        if self.calls == 100:
            self.time.advance(150_000_000)
        return self.time.sleep_until(deadline_ns)


def test_an_emulated_drive_held_up_by_its_host_says_how_far_behind_its_clock_it_ran() -> None:
    """A real-time drive catches up at once on the samples its host held it up for (as a
    drive's clock would have run on) and counts them: held 150 ms from the 99th sample on,
    at 1 kHz, the 100th runs 149 ms late, and 148 samples run more than a period late."""
    import can

    from drive.protocol.codec import Codec
    from drive.settings.emulator import EmulatorSettings
    from emulator.drives.node import DriveNode

    bus = can.Bus(interface="virtual", channel="held-up")
    try:
        settings = EmulatorSettings(mode="realtime", duration_s=0.5)
        node = DriveNode(settings, bus, Codec(), clock=_StalledHost())
        report = node.run()
    finally:
        bus.shutdown()
    assert report["steps"] == 500
    assert report["late_samples"] == 148
    assert report["max_late_ms"] == pytest.approx(149.0, abs=1e-6)
