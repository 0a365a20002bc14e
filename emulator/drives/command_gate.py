"""The emulated drive's rule for which command it applies over each sample (pure).

A command answers a sample.  Over ``[s, s + 1]`` the drive applies the newest command it
took that answers one of its last ``hold`` samples (``s - answered < hold``); older
answers are refused as stale when they arrive and never applied, so a burst of queued
commands after a stall moves nothing.  With ``hold=None`` the last command holds until the
watchdog (ODrive, CiA 402).  The age of what was applied goes back in the feedback.
"""

from __future__ import annotations

from drive.core.timeline import NO_COMMAND


class CommandGate:
    __slots__ = ("answered", "hold", "torque")

    def __init__(self, hold: int | None) -> None:
        self.hold = hold
        self.answered: int | None = None  # the sample the held command answers
        self.torque = 0.0

    def reset(self) -> None:
        self.answered = None
        self.torque = 0.0

    def offer(self, answered: int, torque: float, now: int) -> str | None:
        """Take a command answering ``answered`` at drive sample ``now``; why not, if refused."""
        if answered > now:
            return f"answers sample {answered}, which the drive has not reached ({now})"
        if self.hold is not None and now - answered >= self.hold:
            return f"answers sample {answered}, {now - answered} samples old (stale)"
        if self.answered is not None and answered < self.answered:
            return f"answers sample {answered}, older than the command held ({self.answered})"
        self.answered = answered
        self.torque = torque
        return None

    def select(self, sample: int) -> tuple[float, int]:
        """The torque to apply over ``[sample, sample + 1]`` and its age (``NO_COMMAND``: none)."""
        a = self.answered
        if a is None or (self.hold is not None and sample - a >= self.hold):
            return 0.0, NO_COMMAND
        return self.torque, min(sample - a, NO_COMMAND - 1)
