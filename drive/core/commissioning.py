"""What ``drive commission`` does to an unknown axis, sample by sample: pure, so that it runs
the same against a drive, the emulator, or a plant in a test.

Nothing of the axis is assumed but the torque limit and the window the user gives.  Every
push is ended by the distance it moved, not by a time computed from an inertia nobody
knows yet, and every push is followed by as long a push back (a doublet), so the axis
comes to rest near where it started whatever its inertia:

1. **Direction.**  Pulses of 5, 10, 20, 40 and 80 % of the torque limit, each way, until
   one moves the axis both ways; the encoder must then move with the torque's sign.
2. **Breakaway.**  A slow ramp each way from rest, to the torque at which the axis leaves
   it: the static friction (with the holding torque, a load's part).
3. **Excitation.**  Doublets at 30, 60 and 90 % of the limit, pushing over 15 and 30 %
   of the room the window leaves around the start, each back towards the start and past
   it, so that the travel spans both sides: speeds that vary, and positions, for
   :func:`drive.core.identify.identify` and the position's torques.

The room is the distance from the start to the nearer edge of the window; a position
beyond four fifths of it is a stop (:class:`CommissionStop`), not a guess.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from drive.core.identify import Array
from drive.errors import SafetyFault

PROBE_LEVELS = (0.05, 0.1, 0.2, 0.4, 0.8)  # of the torque limit
DOUBLET_LEVELS = (0.3, 0.6, 0.9)
DOUBLET_REACH = (0.15, 0.3)  # of the room: a doublet's push and brake travel twice it
PROBE_REACH = 0.05  # of the room
BREAKAWAY_S = 0.5  # the breakaway's ramp, from half the probe below to half again the one that moved it
BREAKAWAY_COUNTS = 3  # moved this far from rest, the axis broke away
BREAKAWAY_TOP = 3.0  # the breakaway's ramp ends at this many times the probe that moved the axis
HOLD_RAMP = 5.0  # the holding torque's ramp, torque limits a second
HOLD_COUNTS = 3  # moved more counts than this from where it rested: it runs off
MIN_COUNTS = 40  # the room, at least, in encoder counts
MOVED_COUNTS = 10  # a probe that moved fewer counts did not move the axis


class CommissionStop(SafetyFault):
    """The axis cannot be commissioned as asked; the message says why."""


@dataclass(frozen=True)
class Plan:
    """Attributes:
    torque_limit: N m, the most any push asks.
    window: ``(low, high)``, rad: the positions the axis may take.
    dt: The drive's sample time, s.
    count: The encoder's count, rad.
    longest_push_s: A push that has not moved the axis far enough by then ends anyway.
    settle_s: Longest wait for the axis to come to rest after a doublet.
    """

    torque_limit: float
    window: tuple[float, float]
    dt: float
    count: float
    longest_push_s: float = 1.0
    settle_s: float = 0.5


Script = Generator[float, None, None]


class Commissioning:
    """Feed it every position (:meth:`step`), hold the torque it answers; :attr:`done` when
    it has finished, :attr:`direction` what the probes found."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.x = 0.0  # the latest position
        self.before = 0.0  # the one before it
        self.hold = 0.0  # N m: the torque that holds the axis at rest (a load's, gravity's)
        self.starting = True  # the first rest: where the holding torque is found
        self.breakaway = (math.nan, math.nan)  # N m beyond the holding torque, each way
        self.start: float | None = None
        self.room = 0.0
        self.direction: int | None = None  # +1: the encoder counts with the torque; -1: against
        self.phase = "direction"
        self.done = False
        self.samples: list[int] = []
        self.positions: list[float] = []
        self.torques: list[float] = []  # held from each recorded sample to the next
        self._script: Script | None = None

    def step(self, sample: int, position: float, held: float | None = None) -> float:
        """The position at drive sample ``sample``; the torque to hold from it on.
        ``held``: the mean torque the drive held since the last position (the record's,
        where it differs from what was asked: a lost command, a rounding)."""
        if held is not None and self.torques:
            self.torques[-1] = held
        self.before, self.x = self.x, position
        if self._script is None:
            self._begin(position)
        elif abs(position - self.x0) > 0.8 * self.room:
            raise CommissionStop(
                f"position {position:.6g} rad left the room the window gives ({self.x0 - self.room:.6g} to "
                f"{self.x0 + self.room:.6g} rad, four fifths used) during the {self.phase} phase"
            )
        assert self._script is not None
        try:
            torque = next(self._script)
        except StopIteration:
            self.done = True
            torque = 0.0
        self.samples.append(sample)
        self.positions.append(position)
        self.torques.append(torque)
        return torque

    @property
    def x0(self) -> float:
        assert self.start is not None
        return self.start

    def _begin(self, position: float) -> None:
        low, high = self.plan.window
        if not low < position < high:
            raise CommissionStop(f"position {position:.6g} rad is outside the window [{low:g}, {high:g}]")
        self.start = position
        self.room = min(position - low, high - position)
        if self.room < MIN_COUNTS * self.plan.count:
            raise CommissionStop(
                f"the window leaves {self.room:.3g} rad around the start position {position:.6g} rad, "
                f"fewer than {MIN_COUNTS} counts: too little to commission in"
            )
        self._script = self._run()

    def record(self) -> tuple[Array, Array]:
        """Positions and held torques on the drive's sample grid from the first sample
        (NaN: no position at that sample; the torque held over a gap is the last one)."""
        first = self.samples[0]
        n = self.samples[-1] - first + 1
        x = np.full(n, np.nan)
        u = np.zeros(n)
        for i, (k, pos, torque) in enumerate(zip(self.samples, self.positions, self.torques, strict=True)):
            x[k - first] = pos
            end = self.samples[i + 1] - first if i + 1 < len(self.samples) else n
            u[k - first : end] = torque
        return x, u

    # --- the script ----------------------------------------------------------------------

    def _run(self) -> Script:
        limit = self.plan.torque_limit
        yield from self._settle()
        self.starting = False
        moved = False
        for level in PROBE_LEVELS:
            plus = yield from self._doublet(level * limit, PROBE_REACH * self.room)
            minus = yield from self._doublet(-level * limit, PROBE_REACH * self.room)
            least = MOVED_COUNTS * self.plan.count
            if abs(plus) >= least and abs(minus) >= least:
                moved = True
                break
        if not moved:
            raise CommissionStop(
                f"pulses up to {PROBE_LEVELS[-1]:.0%} of the torque limit ({limit:g} N m) did not move "
                "the axis both ways: friction or a load holds it; give a larger torque limit"
            )
        if plus > 0 and minus < 0:
            self.direction = 1
        elif plus < 0 and minus > 0:
            self.direction = -1
            return  # reported; nothing is identified against a wrong sign
        else:
            raise CommissionStop(
                f"the axis moved {plus:+.4g} rad under +{level * limit:.4g} N m and {minus:+.4g} rad "
                "under the same torque negative: a load or gravity larger than the pulse drives it"
            )
        self.phase = "breakaway"
        low = PROBE_LEVELS[PROBE_LEVELS.index(level) - 1] * limit if level != PROBE_LEVELS[0] else 0.0
        up = yield from self._breakaway(1.0, 0.5 * low, level * limit)
        down = yield from self._breakaway(-1.0, 0.5 * low, level * limit)
        self.breakaway = (up, down)
        self.phase = "excitation"
        way = 1.0
        for level in DOUBLET_LEVELS:
            for reach in DOUBLET_REACH:
                for _ in range(2):
                    # back towards the start, and near it on past it: the travel spans both
                    # sides (turned back each time, it stayed on one: gravity's and cogging's
                    # shapes need the span)
                    if abs(self.x - self.x0) > 0.05 * self.room:
                        way = 1.0 if self.x < self.x0 else -1.0
                    yield from self._doublet(way * level * limit, reach * self.room)

    def _doublet(self, torque: float, reach: float) -> Generator[float, None, float]:
        """Push ``torque`` until the axis moved ``reach`` (or the longest push), push back as
        long (less if it comes back first), then rest; how far the push moved it."""
        dt = self.plan.dt
        start = self.x
        n = 0
        longest = round(self.plan.longest_push_s / dt)
        while abs(self.x - start) < reach and n < longest:
            yield self._held(torque)
            n += 1
        moved = self.x - start
        if abs(moved) >= MOVED_COUNTS * self.plan.count:  # it moves: brake it
            yield from self._brake(torque, moved, n)
        yield from self._settle()
        return moved

    def _brake(self, torque: float, moved: float, n: int) -> Script:
        """``-torque`` until the axis stops: it turned back, or went no further for a while,
        or (where a sample moves it several counts, so its speed is measured) this sample
        stops it, at the share of the torque that does.  On a light axis one sample of
        braking turns metres a second: one that brakes on until it turned back coasts off
        (a gimbal motor left its room so)."""
        h, count = self.plan.dt, self.plan.count
        way = 1.0 if moved > 0 else -1.0
        far = self.x
        speed = None  # along the push, rad/s: the last sample's mean
        slowing = 0.0  # how much one sample of braking takes off it
        idle = 0
        for _ in range(4 * n):  # as long as the push, longer where a load pushes with it
            gone = (self.x - far) * way
            if gone < -2.0 * count:  # it turned back: braked enough
                return
            idle = 0 if gone > 0 else idle + 1
            if idle > max(10, n // 4):  # no further for a while: it stopped
                return
            far = self.x if gone > 0 else far
            now = way * (self.x - self.before) / h
            if speed is not None and speed > now:
                slowing = speed - now
            speed = now
            if now * h > 4.0 * count and slowing and now < 1.5 * slowing:  # this sample stops it
                yield self._held(-torque * max(0.0, now / slowing - 0.5))
                return
            yield self._held(-torque)

    @property
    def breakaway_torque(self) -> float:
        """The breakaway, the mean of both ways (N m; NaN where either was not measured)."""
        return 0.5 * (self.breakaway[0] + self.breakaway[1])

    def _breakaway(self, way: float, low: float, high: float) -> Generator[float, None, float]:
        """The torque beyond the holding torque at which the axis leaves its rest ``way``:
        ramped from ``low``, at the pace that takes it to half again ``high`` (the probe that
        moved it) in :data:`BREAKAWAY_S`, on to :data:`BREAKAWAY_TOP` times ``high`` (a
        probe's push creeps past a static friction well above Coulomb's, LuGre's), until it
        moved :data:`BREAKAWAY_COUNTS`; NaN where it never did.  An upper bound, by the
        ramp's rise while those counts went by."""
        start = self.x
        top = min(BREAKAWAY_TOP * high, self.plan.torque_limit)
        pace = (1.5 * high - low) / BREAKAWAY_S  # N m a second
        n = max(1, round((top - low) / (pace * self.plan.dt)))
        last = math.nan
        for i in range(n + 1):
            if abs(self.x - start) >= BREAKAWAY_COUNTS * self.plan.count:
                break
            last = low + (top - low) * i / n
            yield self._held(way * last)
        else:
            last = math.nan
        yield from self._settle()
        return last

    def _held(self, torque: float) -> float:
        """``torque`` on top of the torque that holds the axis, within the limit."""
        limit = self.plan.torque_limit
        return min(limit, max(-limit, self.hold + torque))

    def _settle(self) -> Generator[float, None, None]:
        """The holding torque until the position held within a count for 30 samples, or the
        time is up.  It is zero, unless the axis runs off without torque (a load or gravity
        beyond its friction: a screw standing up, an arm): then it is ramped against the
        motion, by half as much after each turn, until the axis holds (its friction holds it
        anywhere within a band)."""
        still = 0
        last = self.x
        ramp = HOLD_RAMP * self.plan.torque_limit * self.plan.dt  # N m a sample
        way = 0.0
        longest = (4.0 if self.starting else 1.0) * self.plan.settle_s
        for _ in range(round(longest / self.plan.dt)):
            if still >= 30:
                return
            yield self._held(0.0)
            off = self.x - last
            if abs(off) <= HOLD_COUNTS * self.plan.count:
                still += 1
                continue
            moving = 1.0 if off > 0 else -1.0
            if self.starting:  # it runs off: hold it
                if way and moving != way:  # past the torque that holds it: back, more finely
                    ramp *= 0.5
                way = moving
                self.hold = self._held(-moving * ramp)
            still = 0
            last = self.x
