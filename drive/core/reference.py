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


def span(reference: Reference, duration: float | None) -> tuple[float, float]:
    """The lowest and highest position ``reference`` takes over ``[0, duration]`` s
    (``None``: for ever), exactly for the references above; another callable is sampled
    every millisecond over ``duration`` (for ever: refused)."""
    end = math.inf if duration is None else duration
    if isinstance(reference, Constant):
        return reference.value, reference.value
    if isinstance(reference, Chirp):  # cos over phases [0, rate T^2]
        lo, hi = _cos_range(abs(reference.rate) * end * end)
        return _scaled(reference.amplitude, lo, hi, 0.0)
    if isinstance(reference, Sine):  # sin over phases [0, 2 pi f T]
        phase, a = 2.0 * math.pi * reference.frequency * end, reference.amplitude
        if phase < 0.0:  # sin(-p) = -sin(p)
            phase, a = -phase, -a
        lo, hi = _sin_range(phase)
        return _scaled(a, lo, hi, reference.offset)
    if isinstance(reference, StepRamp):
        ramp = reference.slope * max(0.0, end - reference.ramp_start) if reference.slope else 0.0
        ends = (reference.step, reference.step + ramp)
        return min(ends), max(ends)
    if duration is None:
        raise ConfigError("the span of a reference of unknown form over a run without end")
    values = [reference(i * 1e-3)[0] for i in range(int(duration * 1e3) + 1)]
    return min(values), max(values)


def _cos_range(phase: float) -> tuple[float, float]:
    """cos over ``[0, phase]``."""
    return (-1.0 if phase >= math.pi else math.cos(phase)), 1.0


def _sin_range(phase: float) -> tuple[float, float]:
    """sin over ``[0, phase]``."""
    hi = 1.0 if phase >= 0.5 * math.pi else math.sin(phase)
    lo = -1.0 if phase >= 1.5 * math.pi else min(0.0, math.sin(phase))
    return lo, hi


def _scaled(amplitude: float, lo: float, hi: float, offset: float) -> tuple[float, float]:
    a, b = amplitude * lo, amplitude * hi
    return offset + min(a, b), offset + max(a, b)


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
