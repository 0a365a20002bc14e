"""When a tick happens: on the drive's feedback, or on a local clock.

- :class:`DriveClock`: a tick as soon as every axis has a fresh position; waiting drains
  whatever else is queued, so after a stall only the newest position is answered.  Real
  time is the drive's: the wait is bounded by the feedback timeout.
- :class:`LocalClock`: a tick at each period of the monotonic clock (absolute deadlines,
  sleep then spin); the axes with a fresh position are answered, the others hold their
  last command, and an axis silent for the feedback timeout stops the run.  A tick woken
  a period late or more is followed by the next deadline still ahead: the periods a stall
  took are skipped, not made up by ticks in a burst (frames to a drive that answers each
  would then come faster than it answers, and a drive's sample would last a fraction of
  a period).  Where the bus
  has cycle frames that open the period (CiA 402's SYNC), they go out at the deadline, and
  the tick follows as soon as every axis answered them, or at the end of the window in
  which the drive takes commands (0x1007).  Positions are
  placed at their drive sample by the profile, whatever the clock: from the frame's count,
  the SYNCs sent, or the drive's cadence (:mod:`drive.protocol.drivetime`).
"""

from __future__ import annotations

from typing import Protocol

from drive.errors import SafetyFault
from drive.runtime.loop import ControlLoop


class Clock(Protocol):
    def run(self, loop: ControlLoop, ticks: int | None) -> None: ...


def _no_feedback(loop: ControlLoop, waited_s: float, limit: int) -> SafetyFault:
    missing = [a.name for a in loop.axes if not a.awaiting_answer]
    return SafetyFault(
        f"no valid encoder feedback for {waited_s * 1e3:.0f} ms ({limit} ticks)"
        + (f" from {', '.join(missing)}" if len(loop.axes) > 1 else "")
        + loop.busiest(loop.clock.ns() - round(waited_s * 1e9))
    )


LATE_LOOK = 64  # frames taken in, at most, after a deadline passed


def _late_look(loop: ControlLoop) -> bool:
    """Past the deadline, a last look at what is already queued (a host that stopped this
    process past it left the frames that came meanwhile waiting, and they are not
    silence); bounded, so that a stream of frames that are not fresh cannot hold the
    timeout off.  Whether every axis is fresh then."""
    for _ in range(LATE_LOOK):
        if loop.every_axis_awaits_answer() or not loop.receive(0.0):
            break
    return loop.every_axis_awaits_answer()


def _answered_since(loop: ControlLoop, t_ns: int) -> bool:
    """Whether every axis has a fresh position that came after ``t_ns`` (the SYNC it
    answers), not one of the period before (which came after that period's tick)."""
    for axis in loop.axes:  # noqa: SIM110  # not all() of a generator: a few times a tick
        if not axis.awaiting_answer or axis.t_rx < t_ns:
            return False
    return True


class DriveClock:
    def __init__(
        self, dt: float, feedback_timeout_ticks: int, first_timeout_s: float, wait_s: float | None = None
    ) -> None:
        self.limit = feedback_timeout_ticks
        self.timeout = feedback_timeout_ticks * dt if wait_s is None else wait_s
        self.first = max(self.timeout, first_timeout_s)

    def _wait(self, loop: ControlLoop, timeout: float, since: float) -> None:
        """Until every axis has a fresh position, then whatever else is queued; ``since``:
        when the last tick ended (monotonic ns)."""
        now = loop.clock.ns
        deadline = now() + round(timeout * 1e9)
        queued_ns = -1  # how long the first frame read had waited for this process
        while not loop.every_axis_awaits_answer():
            remaining = (deadline - now()) * 1e-9
            if remaining <= 0:
                if not _late_look(loop):
                    raise _no_feedback(loop, timeout, self.limit)
                break
            if loop.receive(remaining) and queued_ns < 0:
                queued_ns = loop.port.t_read - loop.port.t_rx
        loop.drain()
        if (now() - since) * 1e-9 > self.timeout:  # that long since the last tick
            ours = queued_ns * 1e-9 > self.timeout  # the frames waited for us, or came late
            for axis in loop.axes:
                # the sample before this wait: every axis was fresh at the tick, and answered
                was = axis.answered
                if was is not None and axis.sample is not None:
                    loop.supervisor.behind(axis.name, axis.sample - was, ours)

    def run(self, loop: ControlLoop, ticks: int | None) -> None:
        jitter = loop.stats.jitter_ns
        dt_ns = loop.dt_ns
        last_in = None
        ended = loop.clock.ns()
        k = 0
        while (ticks is None or k < ticks) and not loop.stop.is_set():
            self._wait(loop, self.first if k == 0 else self.timeout, ended)
            t_in = loop.port.t_rx
            late = 0 if last_in is None else abs(t_in - last_in - dt_ns)
            loop.tick(t_in, late, loop.port.t_read)
            if last_in is not None:  # counted once the command is out
                jitter.add(late)
            last_in = t_in
            ended = loop.clock.ns()
            k += 1


class LocalClock:
    def __init__(self, dt: float, feedback_timeout_ticks: int, first_timeout_s: float) -> None:
        self.limit = feedback_timeout_ticks
        self.first = max(first_timeout_s, feedback_timeout_ticks * dt)

    def run(self, loop: ControlLoop, ticks: int | None) -> None:
        clock = loop.clock
        deadline = clock.ns() + round(self.first * 1e9)
        while not loop.every_axis_awaits_answer():
            if clock.ns() > deadline:
                if not _late_look(loop):
                    raise _no_feedback(loop, self.first, self.limit)
                break
            loop.receive(max(0.0, (deadline - clock.ns()) * 1e-9))
        silent = {axis.name: 0 for axis in loop.axes}
        start = clock.ns()
        dt_ns = loop.dt_ns
        first = loop.cycle_first = bool(loop.cycle_window)
        window_ns = loop.window_ns
        k = 0
        while (ticks is None or k < ticks) and not loop.stop.is_set():
            deadline = start + k * dt_ns
            woke = clock.sleep_until(deadline)
            loop.stats.jitter_ns.add(woke - deadline)
            late = woke - deadline
            loop.drain()
            if first:  # the period opens with the SYNC; its answers are waited for, in the window
                loop.send_cycle()
                close = loop.cycle_at + window_ns
                while not _answered_since(loop, loop.cycle_at) and (now := clock.ns()) < close:
                    loop.receive((close - now) * 1e-9)
            for axis in loop.axes:
                silent[axis.name] = 0 if axis.awaiting_answer else silent[axis.name] + 1
                if silent[axis.name] > self.limit:
                    raise SafetyFault(
                        f"no valid encoder feedback for {silent[axis.name]} ticks"
                        + (f" ({axis.name})" if len(loop.axes) > 1 else "")
                        + loop.busiest(woke - silent[axis.name] * dt_ns)
                    )
            loop.tick(woke, late)
            k += 1
            if late >= dt_ns:  # a stall: the periods it took are skipped, not made up in a burst
                due = (clock.ns() - start) // dt_ns + 1  # the next deadline still ahead
                if due > k:
                    loop.stats.periods_skipped += due - k
                    k = due


def make_clock(
    name: str, dt: float, feedback_timeout_ticks: int, first_timeout_s: float, wait_s: float | None = None
) -> Clock:
    if name == "drive":
        return DriveClock(dt, feedback_timeout_ticks, first_timeout_s, wait_s)
    return LocalClock(dt, feedback_timeout_ticks, first_timeout_s)
