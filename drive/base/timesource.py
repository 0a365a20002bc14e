"""The one place the controller's runtime reads the clock.

The port, the loop, the clocks, the sequencer and the traffic log take a
:class:`TimeSource` (by default :data:`SYSTEM`) instead of calling :mod:`time`
themselves, so that a test can run them in simulated time: :class:`SimulatedTime`, whose
``now`` moves only when something sleeps or a simulated bus waits.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

SPIN_NS = 200_000  # the last 0.2 ms before a deadline is spun, not slept


class TimeSource(Protocol):
    """Monotonic time (ns), wall time (s, the epoch of frames' timestamps), and sleeping."""

    def ns(self) -> int: ...

    def wall(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...

    def sleep_until(self, deadline_ns: int) -> int: ...


class SystemTime:
    """The host's clocks: ``perf_counter_ns`` (monotonic) and ``time.time``.  They are the
    time module's own functions, bound as attributes: the tick reads the clock through
    this at the cost of reading it directly (no call of ours in between)."""

    def __init__(self) -> None:
        self.ns: Callable[[], int] = time.perf_counter_ns
        self.wall: Callable[[], float] = time.time
        self.sleep: Callable[[float], None] = time.sleep

    def sleep_until(self, deadline_ns: int) -> int:
        """Sleep most of the way to ``deadline_ns``, spin the rest; returns now."""
        remaining = deadline_ns - time.perf_counter_ns()
        if remaining > SPIN_NS:
            time.sleep((remaining - SPIN_NS) * 1e-9)
        now = time.perf_counter_ns()
        while now < deadline_ns:
            now = time.perf_counter_ns()
        return now


SYSTEM = SystemTime()


class SimulatedTime:
    """Time that moves only when told to: by :meth:`sleep`, :meth:`sleep_until`,
    :meth:`advance` (a simulated bus waiting for its next frame), never by itself.  Wall
    time is ``epoch`` plus the monotonic time (a small epoch keeps nanoseconds in a float's
    seconds)."""

    def __init__(self, epoch: float = 1000.0) -> None:
        self.now_ns = 0
        self.epoch = epoch

    def ns(self) -> int:
        return self.now_ns

    def wall(self) -> float:
        return self.epoch + self.now_ns * 1e-9

    def advance(self, ns: int) -> None:
        self.now_ns += max(0, ns)

    def sleep(self, seconds: float) -> None:
        self.advance(round(seconds * 1e9))

    def sleep_until(self, deadline_ns: int) -> int:
        self.now_ns = max(self.now_ns, deadline_ns)
        return self.now_ns
