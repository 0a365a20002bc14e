"""Receive-side check of the AUTOSAR E2E rolling counter (the CRC is checked by the codec)."""

from __future__ import annotations


class CounterCheck:
    """Accepts a 4-bit counter that advanced by 1 to ``max_delta`` since the last frame.

    A delta of 0 is a repeated frame and is refused; a delta above ``max_delta`` is a
    stale or reordered frame and is refused too.  Deltas of 2 or more are accepted and the
    frames skipped are counted as lost.
    """

    __slots__ = ("last", "lost", "max_delta")

    def __init__(self, max_delta: int = 3) -> None:
        if not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta must be between 1 and 14, got {max_delta}")
        self.max_delta = max_delta
        self.last: int | None = None
        self.lost = 0

    def check(self, counter: int) -> str | None:
        """``None`` if the frame is fresh, else why it is refused (``repeated``, ``stale``)."""
        if self.last is None:
            self.last = counter
            return None
        delta = (counter - self.last) & 0xF
        if delta == 0:
            return "repeated"
        if delta > self.max_delta:
            return "stale"
        self.lost += delta - 1
        self.last = counter
        return None
