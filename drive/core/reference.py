"""Position references with exact first and second derivatives.

Each reference is a callable ``ref(t) -> (r, r_dot, r_ddot)``; ``t`` is the time since the
start of the run, which the caller computes from the tick index (no clock here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from drive.errors import ConfigError


class Reference(Protocol):
    def __call__(self, t: float) -> tuple[float, float, float]: ...


@dataclass(frozen=True)
class Chirp:
    """The paper's reference ``r = amplitude cos(rate t^2)`` (``w(t) = 0.01 t``)."""

    amplitude: float = 1.0
    rate: float = 0.01

    def __call__(self, t: float) -> tuple[float, float, float]:
        phase = self.rate * t * t
        s = math.sin(phase)
        c = math.cos(phase)
        w = 2.0 * self.rate * t  # instantaneous frequency
        a = self.amplitude
        return a * c, -a * w * s, -a * (2.0 * self.rate * s + w * w * c)


@dataclass(frozen=True)
class StepRamp:
    """A step of ``step`` at t = 0, then from ``ramp_start`` a ramp of ``slope`` per second.

    The paper gives no numbers for its Fig. 6; these defaults (1 rad, ramp from 10 s at
    0.05 rad/s) are ours.  The derivative jumps at ``ramp_start``; the returned
    derivatives are the right-hand ones.
    """

    step: float = 1.0
    ramp_start: float = 10.0
    slope: float = 0.05

    def __call__(self, t: float) -> tuple[float, float, float]:
        if t < self.ramp_start:
            return self.step, 0.0, 0.0
        return self.step + self.slope * (t - self.ramp_start), self.slope, 0.0


@dataclass(frozen=True)
class Constant:
    """A set point held for the whole run (no excitation: parameters do not converge)."""

    value: float = 1.0

    def __call__(self, t: float) -> tuple[float, float, float]:
        return self.value, 0.0, 0.0


@dataclass(frozen=True)
class Sine:
    """``offset + amplitude sin(2 pi frequency t)``."""

    amplitude: float = 1.0
    frequency: float = 0.5
    offset: float = 0.0

    def __call__(self, t: float) -> tuple[float, float, float]:
        w = 2.0 * math.pi * self.frequency
        s = math.sin(w * t)
        c = math.cos(w * t)
        a = self.amplitude
        return self.offset + a * s, a * w * c, -a * w * w * s


REFERENCES: dict[str, type[Chirp] | type[StepRamp] | type[Constant] | type[Sine]] = {
    "chirp": Chirp,
    "step-ramp": StepRamp,
    "constant": Constant,
    "sine": Sine,
}


def make_reference(name: str, **params: Any) -> Reference:
    """Build a reference by name (``chirp``, ``step-ramp``, ``constant``, ``sine``)."""
    try:
        cls = REFERENCES[name]
    except KeyError:
        raise ConfigError(f"unknown reference {name!r}; expected one of {', '.join(REFERENCES)}") from None
    try:
        ref: Reference = cls(**params)
    except TypeError as exc:
        raise ConfigError(f"reference {name!r}: {exc}") from None
    return ref
