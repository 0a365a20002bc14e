"""Seeded fault injection on the emulated drive's feedback path and state.

Every fault is off by default and starts at ``start_s`` of plant time.  Rates are
probabilities per feedback frame, drawn from one seeded generator, so a campaign repeats.
"""

from __future__ import annotations

import random
from collections import deque

from drive.settings.faults import FaultSettings


class FaultInjector:
    """Decides, per feedback frame, what actually goes on the bus."""

    def __init__(self, settings: FaultSettings, dt: float) -> None:
        self.s = settings
        self.dt = dt
        self.rng = random.Random(settings.seed)
        self._held: bytes | None = None
        self._previous: bytes | None = None
        self._delayed: list[bytes] = []
        self.injected = 0  # frames altered, dropped or added
        self.first_step: int | None = None  # sample of the first fault injected
        self.glitch_applied = False
        self._applied: deque[float] = deque(maxlen=settings.applied_lag_statuses + 1)

    def active(self, step: int) -> bool:
        return step * self.dt >= self.s.start_s

    def _hit(self, step: int) -> None:
        self.injected += 1
        if self.first_step is None:
            self.first_step = step

    def position_offset(self, step: int) -> int:
        """Counts added to the encoder from ``start_s`` on (the glitch)."""
        if self.s.glitch_counts and self.active(step):
            if not self.glitch_applied:
                self._hit(step)
            self.glitch_applied = True
            return self.s.glitch_counts
        return 0

    def reported_applied(self, applied: float, step: int) -> float:
        """The applied torque a status report says at ``step``: ``applied``, or from
        ``start_s`` on the one of ``applied_lag_statuses`` reports before."""
        if not self.s.applied_lag_statuses or not self.active(step):
            return applied
        self._applied.append(applied)
        return self._applied[0]

    def foreign(self, step: int) -> float:
        """The torque another sender adds at ``step``, N m."""
        return self.s.foreign_torque if self.s.foreign_torque and self.active(step) else 0.0

    def drive_fault(self, step: int) -> bool:
        if self.s.drive_fault and self.active(step):
            self._hit(step)
            return True
        return False

    def drive_disables(self, step: int) -> bool:
        if self.s.drive_disable and self.active(step):
            self._hit(step)
            return True
        return False

    def feedback(self, data: bytes, step: int) -> list[bytes]:
        """The frames to send now in place of ``data``."""
        s = self.s
        previous, self._previous = self._previous, data
        if not self.active(step):
            return [data]
        t = step * self.dt - s.start_s
        if s.silence_s and t < s.silence_s:
            self._hit(step)
            return []
        out = [data]
        r = self.rng.random
        if s.drop_rate and r() < s.drop_rate:
            self._hit(step)
            out = []
        elif s.corrupt_rate and r() < s.corrupt_rate:
            self._hit(step)
            bit = self.rng.randrange(8, 64)  # not in byte 0: the CRC itself stays as sent
            flipped = bytearray(data)
            flipped[bit // 8] ^= 1 << (bit % 8)
            out = [bytes(flipped), data]
        elif s.stale_rate and previous is not None and r() < s.stale_rate:
            self._hit(step)
            out = [previous, data]
        elif s.duplicate_rate and r() < s.duplicate_rate:
            self._hit(step)
            out = [data, data]
        if s.reorder_rate:
            if self._held is not None:
                out, self._held = [*out, self._held], None
            elif out and r() < s.reorder_rate:
                self._hit(step)
                self._held, out = out[0], out[1:]
        if s.delay_samples:
            if self.first_step is None:
                self.first_step = step
            self._delayed.extend(out)
            out = []
            while len(self._delayed) > s.delay_samples:
                out.append(self._delayed.pop(0))
        return out
