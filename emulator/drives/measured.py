"""The torque a drive reports as measured, from the torque it applied (pure: no clock).

A drive computes the torque it reports from its phase currents, so the report lags the
torque commanded by the current loop's response, carries the current sensors' noise, and
the motor's ripple with position.  A report that echoed the command exactly would let a
supervisor tell another sender by any difference at all; no real drive is that kind.
"""

from __future__ import annotations

import math
import random

from drive.settings.emulator import MeasuredTorque


class TorqueMeasurement:
    """``settings`` scaled by ``rated`` (N m), sampled every ``dt`` s."""

    def __init__(self, settings: MeasuredTorque, rated: float, dt: float) -> None:
        tau = settings.lag_ms * 1e-3
        self.decay = math.exp(-dt / tau) if tau > 0.0 else 0.0  # of the lag over one sample
        self.sigma = settings.noise * rated
        self.ripple = settings.ripple * rated
        self.per_rev = settings.ripple_per_rev
        self.rng = random.Random(settings.seed)
        self.current = 0.0  # the current loop's torque, N m
        self.value = 0.0  # the latest measurement, N m

    def step(self, applied: float, position: float) -> float:
        """The measurement at the end of a sample over which ``applied`` N m was commanded,
        at ``position`` rad."""
        self.current = applied + (self.current - applied) * self.decay
        value = self.current
        if self.sigma:
            value += self.rng.gauss(0.0, self.sigma)
        if self.ripple:
            value += self.ripple * math.sin(self.per_rev * position)
        self.value = value
        return value

    def reset(self) -> None:
        """No current: the drive stopped applying torque."""
        self.current = 0.0
        self.value = 0.0
