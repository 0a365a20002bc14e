"""Drive time: the drive's sample count, from the frames' own index where they carry one,
else from receive timestamps.

- :class:`SampleClock`: a frame's index that wraps (the built-in drive's 16 bits),
  unwrapped into the sample count; the drive's own word on its time.
- :class:`Cadence`: a drive that sends its position once per sample on its own clock (an
  ODrive's Get_Encoder_Estimates).  A frame is never early, only late (the bus, a
  gateway, the receiving host): the time of each sample's slot is tracked as the lower
  envelope of the arrivals (down at once, up slowly), its period as the envelope's slope
  (drift allowed), and a frame is placed in the newest slot that began at least
  ``LATE`` periods before it arrived.  A lost frame leaves a slot empty, so the next one
  counts two samples; a frame late by up to ``LATE`` periods is still its own sample; a
  frame the program reads late still carries its own receive time.  A frame later than
  that takes the next slot, and the frame of that slot, coming within it, is the
  caller's to drop (as it drops a repetition or another sender's).  Until
  ``PACE_FRAMES`` frames in a row are seen to come at the period asked (a lockstep peer
  steps at the programs' pace, not the wall clock's; frames queued before the program
  first read share one stamp), frames are counted one sample each.
- :class:`SyncGrid`: a drive that samples at each SYNC the controller sends (CiA 402
  synchronous PDOs): a frame belongs to the newest SYNC sent before it arrived.

Timestamps are the frames' own (``can.Message.timestamp``: the kernel's on SocketCAN, as
the traffic log keeps them), so the loop and the replay of its log place every frame at
the same sample.  Pure: no clock, no bus.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

from drive.errors import ConfigError

PACE_FRAMES = 8  # intervals timed before the cadence is trusted to place frames
PACE_BAND = (0.8, 1.25)  # the median interval against the period asked, to trust it
PACE_GIVE_UP_S = 10.0  # of frames counted (at the period asked) before the pace is not looked for
LATE = 0.75  # periods a frame may come after its slot began and still be its slot's
DOWN_GAIN = 0.5  # of an early arrival taken into the envelope (it is the truer slot time)
UP_GAIN = 0.02  # of a late one (the envelope rises only as the drive's clock runs slow)
SLOPE_SAMPLES = 256  # samples over which the envelope's slope gives the period
PERIOD_SPAN = 0.02  # the period tracked within 2 % of the one asked (clocks drift by ppm)


class Cadence:
    """Samples of a stream sent once per ``period_s`` on the drive's clock.

    ``wall_time`` False (a lockstep peer): every frame counts one sample, always.
    """

    __slots__ = (
        "_give_up",
        "_mark",
        "_times",
        "engaged",
        "period",
        "period_asked",
        "sample",
        "t_slot",
        "wall_time",
    )

    def __init__(self, period_s: float, wall_time: bool = True) -> None:
        if not period_s > 0:
            raise ConfigError(f"a cadence needs a period > 0 s, got {period_s}")
        self.period_asked = self.period = period_s
        self.wall_time = wall_time
        self.engaged = False  # placing by arrival time (else counting frames)
        self.sample = -1  # the slot of the last frame placed
        self.t_slot = 0.0  # when that slot began, as tracked
        self._times: deque[float] | None = deque(maxlen=PACE_FRAMES + 1) if wall_time else None
        self._give_up = round(PACE_GIVE_UP_S / period_s)
        self._mark = (0, 0.0)  # (sample, slot time) where the period was last measured

    def place(self, t: float) -> int:
        """The sample of a frame that arrived at ``t`` (s); the same as the last for a frame
        that came within the last one's slot (a repetition, or another sender's: the
        caller decides)."""
        if not self.engaged:
            return self._count(t)
        p = self.period
        n = math.ceil((t - self.t_slot) / p - LATE)
        if n < 1:
            return self.sample
        slot = self.t_slot + n * p
        err = t - slot
        self.t_slot = slot + (DOWN_GAIN if err < 0 else UP_GAIN) * err
        self.sample += n
        if self.sample - self._mark[0] >= SLOPE_SAMPLES:
            self._measure_period()
        return self.sample

    def _measure_period(self) -> None:
        k0, t0 = self._mark
        slope = (self.t_slot - t0) / (self.sample - k0)
        asked = self.period_asked
        self.period = min(
            max(0.5 * (self.period + slope), asked * (1 - PERIOD_SPAN)), asked * (1 + PERIOD_SPAN)
        )
        self._mark = (self.sample, self.t_slot)

    def _count(self, t: float) -> int:
        self.sample += 1
        times = self._times
        if times is None:
            return self.sample
        times.append(t)
        if len(times) > PACE_FRAMES:
            gaps = sorted(b - a for a, b in itertools.pairwise(times))
            median = gaps[len(gaps) // 2] / self.period_asked
            if PACE_BAND[0] <= median <= PACE_BAND[1]:
                self.engaged = True
                # the current slot: the earliest of the frames timed, carried to it, that is
                # not a period before the rest (a loss among them shifts those before it)
                p = self.period_asked
                projected = sorted(u + k * p for k, u in enumerate(reversed(times)))
                median = projected[len(projected) // 2]
                self.t_slot = next(u for u in projected if u >= median - LATE * p)
                self._mark = (self.sample, self.t_slot)
                self._times = None
            elif self.sample >= self._give_up:  # a lockstep peer: its frames are counted
                self._times = None
        return self.sample


class SyncGrid:
    """Samples counted in SYNCs: a frame arriving at ``t`` answers the newest SYNC sent at
    or before ``t`` (its send time as stamped); the SYNCs count from 1."""

    __slots__ = ("_recent", "sent")

    def __init__(self, keep: int = 64) -> None:
        self.sent = 0  # SYNCs sent so far
        self._recent: deque[float] = deque(maxlen=keep)  # their send times, the newest last

    def synced(self, t: float) -> None:
        """A SYNC went out at ``t``."""
        self.sent += 1
        self._recent.append(t)

    def place(self, t: float) -> int:
        """The SYNC a frame that arrived at ``t`` answers (0: before the first)."""
        k = self.sent
        for stamp in reversed(self._recent):
            if stamp <= t:
                break
            k -= 1
        return k


def nearest(last: int, raw: int, bits: int = 16) -> int:
    """The sample nearest ``last`` whose low ``bits`` are ``raw``: a wrapping index
    unwrapped around a sample known (a command's answer, a status)."""
    half = 1 << (bits - 1)
    return last + ((raw - last + half) & ((1 << bits) - 1)) - half


class SampleClock:
    """The drive's sample count from a ``bits``-wide index that wraps.

    :meth:`advance` takes a new frame's index: the samples since the last accepted one
    (at least 1), or 0 for a frame not newer than it (repeated, old or reordered), which the
    caller refuses.  Steps of half the range or more are taken as old frames, so the index
    must be at least twice as wide as the longest gap the receiver tolerates.
    """

    __slots__ = ("_bits", "_half", "_mask", "sample")

    def __init__(self, bits: int = 16) -> None:
        self._bits = bits
        self._mask = (1 << bits) - 1
        self._half = 1 << (bits - 1)
        self.sample: int | None = None  # unwrapped index of the last accepted frame

    def reset(self) -> None:
        self.sample = None

    def advance(self, raw: int) -> int:
        last = self.sample
        if last is None:
            self.sample = raw
            return 1
        delta = (raw - last) & self._mask
        if delta == 0 or delta >= self._half:
            return 0
        self.sample = last + delta
        return delta

    def near(self, raw: int) -> int:
        """The unwrapped sample nearest the last accepted one for ``raw`` (a status, a
        command's answer); ``raw`` itself before any frame was accepted."""
        last = self.sample
        if last is None:
            return raw
        return nearest(last, raw, self._bits)

    @property
    def max_gap(self) -> int:
        return self._half - 1
