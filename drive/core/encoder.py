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
    return math.floor(position / quantum(bits) + 0.5)


def counts_to_position(counts: int, bits: int) -> float:
    return counts * quantum(bits)


def reading(position: float, q: float) -> float:
    """What an encoder of quantum ``q`` rad reports at ``position``: the position of the
    nearest count, to the bit as ``counts_to_position(position_to_counts(...))``, with the
    quantum computed once by the caller (a simulation's per-sample path)."""
    return math.floor(position / q + 0.5) * q
