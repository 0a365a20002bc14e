"""Encoder counts and positions.

The drive reports a signed multi-turn count; ``bits`` counts per revolution give the
quantum ``2 pi / 2**bits`` rad.  The emulator quantises with :func:`position_to_counts`
and the controller converts back with :func:`counts_to_position`, so an offline run and a
run over the bus see the same positions to the last bit.
"""

from __future__ import annotations

import math

from drive.core.units import TWO_PI
from drive.errors import ConfigError


def quantum(bits: int) -> float:
    """Radians per count."""
    if not 1 <= bits <= 31:
        raise ConfigError(f"encoder bits must be between 1 and 31, got {bits!r}")
    return TWO_PI / (1 << bits)


def position_to_counts(position: float, bits: int) -> int:
    """Nearest count (ties up) to ``position`` rad."""
    return nearest_count(position, quantum(bits))


def nearest_count(position: float, q: float) -> int:
    """Nearest count (ties up) to ``position`` rad, for a count of ``q`` rad."""
    return math.floor(position / q + 0.5)


def counts_to_position(counts: int, bits: int) -> float:
    return counts * quantum(bits)


class CountCell:
    """The observer's position, held within the inner half of the measured count's cell.

    A count of quantum ``q`` says only that the shaft is within ``q / 2`` of the count's
    centre.  Fed the centres as exact positions, the observer takes the steps of the
    quantisation error for motion, and at a fast rate on a coarse encoder those steps come
    in step with its own speed estimate and bias the friction estimates.  Held within the
    whole cell instead, its position rides the cell's edges and lags.  Between the two,
    each increment the observer is fed takes its own predicted position (the last one plus
    the step its speed predicts) to the nearest point within ``q / 4`` of the count's
    centre; measured in ``docs/sampled-law.md``.
    """

    __slots__ = ("half", "position")

    def __init__(self, q: float) -> None:
        if not q > 0.0:
            raise ConfigError(f"a count's quantum must be > 0 rad, got {q!r}")
        self.half = 0.25 * q  # half the width of the cell's inner half
        self.position = 0.0

    def start(self, measured: float) -> None:
        self.position = measured

    def increment(self, measured: float, predicted_step: float) -> float:
        """The increment to feed the observer for a new count at ``measured`` rad, its speed
        predicting ``predicted_step`` rad since the last one."""
        last = self.position
        predicted = last + predicted_step
        low = measured - self.half
        high = measured + self.half
        held = low if predicted < low else high if predicted > high else predicted
        self.position = held
        return held - last


def reading(position: float, q: float) -> float:
    """What an encoder of quantum ``q`` rad reports at ``position``: the position of the
    nearest count, to the bit as ``counts_to_position(position_to_counts(...))``, with the
    quantum computed once by the caller (a simulation's per-sample path)."""
    return nearest_count(position, q) * q
