"""The envelope an axis is kept in: a position window, a speed limit, a torque slew limit,
and a runaway check.

All of it acts on what the controller already has each sample (the measured position,
the observer's speed, the law's command) and changes the command before it is sent, so
the observer is fed the torque the drive really held.  What cannot be kept is a stop,
named: :class:`EnvelopeStop`.

Braking (``docs/safety.md``, "The envelope"): from the estimated speed ``v``, the torque
limit ``T`` and the inertia ``J``, the axis needs ``J v^2 / (2 T)`` to stop at full
torque, plus the sample its command is held over (``|v| h``), plus, with a slew limit,
the travel while the command ramps to full braking, all of it a quarter longer (the
observer's speed lags the axis's in a hard brake), plus a count of the encoder; once the
edge ahead is no farther,
the command is full braking, whatever the law asked.

The runaway check looks for what a wrong sign (the encoder counting against the torque,
a torque constant of the wrong sign) or a load the axis cannot hold look like: the law's
command saturated, pushing to shrink a tracking error that grows, while the measured
position accelerates *against* that torque.  Healthy motion at the torque limit
accelerates with it (a step, a reference too fast to follow) or decelerates under it (a
brake), so neither is mistaken for one.  The acceleration is the positions' second
difference over the two halves of the saturated stretch, against a margin of two counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drive.errors import ConfigError, SafetyFault

BRAKING_MARGIN = 1.25  # on the stopping distance: the observer's speed lags in a hard brake
RING = 64  # positions the runaway check remembers: it compares halves of up to 32 samples


class EnvelopeStop(SafetyFault):
    """The axis left its envelope (window, speed) or ran away: the run stops."""


@dataclass(frozen=True)
class EnvelopeConfig:
    """Attributes:
    window: ``(low, high)`` positions, rad, the axis must stay within; ``None``: none.
    speed_limit: Estimated speed, rad/s, beyond which no torque may speed the axis up.
    speed_tolerance: An estimated speed beyond ``speed_tolerance * speed_limit`` stops the run.
    torque_slew: Largest change of the command, N m/s.
    runaway_samples: Saturated samples before the runaway check may judge (0: off).
    count: The encoder's count, rad: the runaway check's margin is two of them.
    """

    window: tuple[float, float] | None = None
    speed_limit: float = math.inf
    speed_tolerance: float = 1.2
    torque_slew: float = math.inf
    runaway_samples: int = 6
    count: float = 0.0

    def __post_init__(self) -> None:
        if self.window is not None and not self.window[0] < self.window[1]:
            raise ConfigError(f"window must be (low, high) with low < high, got {self.window!r}")
        if not self.speed_limit > 0.0 or not self.torque_slew > 0.0 or not self.speed_tolerance >= 1.0:
            raise ConfigError("speed_limit and torque_slew must be > 0 and speed_tolerance >= 1")
        if not 0 <= self.runaway_samples <= RING // 2:
            raise ConfigError(f"runaway_samples must be within 0 to {RING // 2}, got {self.runaway_samples}")


class Envelope:
    """The envelope of one axis, with the state its checks keep between samples."""

    def __init__(self, config: EnvelopeConfig, dt: float, inertia: float, limit: float) -> None:
        self.config = config
        self.dt = dt
        self.inertia = inertia
        self.limit = limit
        low, high = config.window if config.window is not None else (-math.inf, math.inf)
        self.low = low
        self.high = high
        self.speed_limit = config.speed_limit
        self.speed_stop = config.speed_limit * config.speed_tolerance
        self.slew = config.torque_slew * dt  # per sample
        self.count = config.count
        self.margin = 2.0 * config.count
        self.runaway_samples = config.runaway_samples
        # what each sample must look at: the default envelope is the runaway check alone
        self.windowed = config.window is not None
        self.limited = config.speed_limit != math.inf
        self.slewed = config.torque_slew != math.inf
        self.checks = self.windowed or self.limited  # check() has something to do
        self.shapes = self.checks or self.slewed  # shape() has something to do
        self.ring = [0.0] * RING  # positions of the saturated stretch, by its sample index
        self.stretch = 0  # samples in the current saturated stretch
        self.push = 0.0  # its torque's sign
        self.error0 = 0.0  # the tracking error where it began
        self.start = 0.0  # and the position
        self.last = 0.0  # the last position checked
        self.measured = 0.0  # and the speed of its increment, rad/s
        self.braking = 0  # samples the command was braking for the window (counted for the summary)

    def check(self, position: float, speed: float, sample: int, samples: int = 0) -> None:
        """A measured position, ``samples`` after the last (0: the first), and the observer's
        speed: within the window and the speed stop?"""
        if self.windowed:
            self.measured = (position - self.last) / (samples * self.dt) if samples else 0.0
            self.last = position
            if not self.low <= position <= self.high:
                raise EnvelopeStop(
                    f"position {position:.6g} rad outside the window [{self.low:g}, {self.high:g}] at "
                    f"sample {sample} (estimated speed {speed:.3g} rad/s)"
                )
        if self.limited and not -self.speed_stop <= speed <= self.speed_stop:
            raise EnvelopeStop(
                f"estimated speed {speed:.4g} rad/s beyond {self.config.speed_tolerance:g} x the speed "
                f"limit {self.speed_limit:g} rad/s at sample {sample}"
            )

    def shape(self, torque: float, previous: float, position: float, speed: float) -> float:
        """The command ``torque`` as the envelope lets it out, ``previous`` the last one,
        ``speed`` the observer's."""
        if self.limited and (
            (speed > self.speed_limit and torque > 0.0) or (speed < -self.speed_limit and torque < 0.0)
        ):
            torque = 0.0  # no push beyond the speed limit; friction and the law slow it
        if self.windowed:
            torque = self._brake(torque, previous, position, speed)
        if self.slewed:
            slew = self.slew
            if torque > previous + slew:
                torque = previous + slew
            elif torque < previous - slew:
                torque = previous - slew
        return torque

    def _brake(self, torque: float, previous: float, position: float, speed: float) -> float:
        """Full braking where the edge ahead is no farther than the stopping distance."""
        # the observer lags in a transient: the last increment's speed is judged too
        for v in (speed, self.measured):
            way = v if v != 0.0 else torque  # the way it moves, or is about to
            if way == 0.0:
                continue
            ahead = self.high - position if way > 0.0 else position - self.low
            if ahead <= self.stopping_distance(
                v, max(previous, torque) if way > 0.0 else min(previous, torque)
            ):
                self.braking += 1
                return -self.limit if way > 0.0 else self.limit
        return torque

    def stopping_distance(self, speed: float, push: float) -> float:
        """Travel, rad, before the axis at ``speed`` stops under full braking, ``push`` (the
        larger along the motion of the held command and the law's) held one more sample,
        then ramped to full braking at the slew limit."""
        v = abs(speed)
        limit = self.limit
        forward = max(push if speed >= 0.0 else -push, 0.0)  # the push along the motion
        h = self.dt
        v += forward / self.inertia * h  # the sample it may still be held over
        ramp = 0.0
        if self.slew != math.inf:
            ramp = (forward + limit) / self.slew * h  # seconds to full braking
            v += forward**2 / (2.0 * self.inertia * self.slew / h)  # highest where the ramp crosses zero
        # with a quarter more, for an estimated speed that lags the axis's in a hard brake, and
        # the encoder's count: the position is known to within it
        return BRAKING_MARGIN * (v * (h + ramp) + self.inertia * v * v / (2.0 * limit)) + self.count

    def runaway(self, torque: float, saturated: bool, error: float, position: float, sample: int) -> None:
        """Judge the law's command ``torque`` (saturated or not) against the tracking error
        ``r - x`` and the measured position; raises :class:`EnvelopeStop` on a runaway."""
        n = self.runaway_samples
        if n == 0:
            return
        if not saturated:
            self.stretch = 0
            return
        push = 1.0 if torque > 0.0 else -1.0
        if push * error <= 0.0:
            self.stretch = 0
            return
        if self.stretch == 0 or push != self.push:
            self.stretch = 0
            self.push = push
            self.error0 = error
            self.start = position
        self.ring[self.stretch % RING] = position
        self.stretch += 1
        k = self.stretch - 1  # index of this sample in the stretch
        if self.stretch < n or abs(error) <= abs(self.error0):
            return
        m = min(k // 2, RING // 2 - 1)
        ring = self.ring
        start = ring[(k - 2 * m) % RING]
        mid = ring[(k - m) % RING]
        along = push * (position - 2.0 * mid + start)  # the torque's push on the measured motion
        if along < -self.margin:
            raise EnvelopeStop(
                f"runaway at sample {sample}: for {self.stretch} samples the torque was saturated at "
                f"{push * self.limit:+.4g} N m to shrink the tracking error, which grew from "
                f"{self.error0:.4g} to {error:.4g} rad while the position accelerated against the "
                f"torque (it moved {position - self.start:+.4g} rad): the encoder counts against the "
                "torque (a wrong sign), a load it cannot hold, or an inertia grossly wrong"
            )
