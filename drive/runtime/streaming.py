"""Per-tick statistics in fixed memory: a run may last until a signal.

- :class:`Histogram` keeps durations in log-spaced buckets (64 to each power of two, so
  a bucket spans at most 1/64 of its value; below 128 ns each nanosecond its own) and the
  exact maximum: percentiles within 1.6 %, from 4 KiB whatever the run's length.
- :class:`TailRms` keeps the sum of squares and the largest magnitude of blocks of
  consecutive values; when the blocks fill their room, neighbours merge and blocks
  double.  The RMS and maximum over the last fraction of the values are exact up to
  ``room`` values, then cover that fraction to within one block (1/2048 of the run).
"""

from __future__ import annotations

import math
from array import array

from drive.errors import ConfigError

SUB_BITS = 6  # 2**6 buckets to each power of two
_SUB = 1 << SUB_BITS
_EXACT = 2 * _SUB  # values below this have a bucket each
BUCKETS = _SUB * 48  # up to 2**47 ns (a day and a half)


def _lower(index: int) -> int:
    """The smallest value of bucket ``index``."""
    if index < _EXACT:
        return index
    shift = (index >> SUB_BITS) - 1
    return ((index & (_SUB - 1)) | _SUB) << shift


class Histogram:
    """Durations in ns, counted in log-spaced buckets; ``add`` allocates nothing."""

    __slots__ = ("count", "counts", "max")

    def __init__(self) -> None:
        self.counts = array("q", bytes(8 * BUCKETS))
        self.count = 0
        self.max = 0

    def add(self, value: int) -> None:
        if value >= _EXACT:  # 64 buckets to each power of two; below, one a nanosecond
            shift = value.bit_length() - SUB_BITS - 1
            index = (shift << SUB_BITS) + (value >> shift)
            self.counts[index if index < BUCKETS else BUCKETS - 1] += 1
        else:
            self.counts[value if value > 0 else 0] += 1
        self.count += 1
        if value > self.max:
            self.max = value

    def percentile(self, q: float) -> float:
        """The ``q`` th percentile (nearest rank), at the middle of its bucket; NaN when empty."""
        if not self.count:
            return math.nan
        rank = max(1, math.ceil(q / 100.0 * self.count))
        seen = 0
        for index, n in enumerate(self.counts):
            seen += n
            if seen >= rank:
                low = _lower(index)
                width = _lower(index + 1) - low
                return min(low + (width - 1) / 2.0, float(self.max))
        return float(self.max)

    def summary_us(self, qs: tuple[float, ...] = (50.0, 99.0)) -> dict[str, float]:
        """``{"p50": .., "p99": .., "max": ..}`` in microseconds (NaN when empty)."""
        out = {f"p{q:g}": self.percentile(q) * 1e-3 for q in qs}
        out["max"] = self.max * 1e-3 if self.count else math.nan
        return out


def _larger(a: float, b: float) -> float:
    """The larger of two magnitudes, NaN if either is (it must show)."""
    return b if b > a or b != b else a


class TailRms:
    """The RMS and largest magnitude of the last ``fraction`` of a stream of values."""

    __slots__ = ("_block", "_max", "_n", "_sq", "_x_max", "_x_n", "_x_sq", "room")

    def __init__(self, room: int = 4096) -> None:
        if room < 4 or room % 2:
            raise ConfigError(f"room must be an even number of blocks, at least 4, got {room}")
        self.room = room
        self._block = 1  # values to a full block
        # C arrays: a full block keeps no Python object
        self._sq = array("d")
        self._max = array("d")
        self._n = array("q")
        self._x_sq = 0.0  # the block being filled
        self._x_max = 0.0
        self._x_n = 0

    def add(self, x: float) -> None:
        self._x_sq += x * x
        self._x_max = _larger(self._x_max, abs(x))
        self._x_n += 1
        if self._x_n == self._block:
            self._sq.append(self._x_sq)
            self._max.append(self._x_max)
            self._n.append(self._x_n)
            self._x_sq, self._x_max, self._x_n = 0.0, 0.0, 0
            if len(self._n) == self.room:
                self._merge()

    def _merge(self) -> None:
        sq, mx, n = self._sq, self._max, self._n
        self._sq = array("d", [sq[i] + sq[i + 1] for i in range(0, len(sq), 2)])
        self._max = array("d", [_larger(mx[i], mx[i + 1]) for i in range(0, len(mx), 2)])
        self._n = array("q", [n[i] + n[i + 1] for i in range(0, len(n), 2)])
        self._block *= 2

    @property
    def count(self) -> int:
        return sum(self._n) + self._x_n

    def tail(self, fraction: float = 0.2) -> tuple[float, float]:
        """(RMS, max |x|) over the last ``fraction`` of the values (at least that many, by
        whole blocks); NaNs when there are none."""
        total = self.count
        need = total - int((1.0 - fraction) * total)
        if need <= 0:
            return math.nan, math.nan
        sq, mx, n = self._x_sq, self._x_max, self._x_n
        for i in range(len(self._n) - 1, -1, -1):
            if n >= need:
                break
            sq += self._sq[i]
            mx = _larger(mx, self._max[i])
            n += self._n[i]
        return math.sqrt(sq / n), mx
