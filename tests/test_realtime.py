"""What the loop asks of the kernel for real time, and gives back."""

from __future__ import annotations

import os
import threading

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
