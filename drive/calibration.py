"""The yardstick benchmarks print beside their timings, since this machine's speed drifts
from one minute to the next: a fixed pure-Python workload."""

from __future__ import annotations

import math
import time


def _calibration_tick(x: float) -> float:
    return math.tanh(100.0 * x) * 0.5 + x * x


def calibration(ticks: int) -> float:
    """Seconds for a fixed pure-Python workload: the yardstick that benchmarks print beside
    their own timings, since this machine's speed drifts from one minute to the next."""
    start = time.perf_counter()
    for k in range(ticks):
        _calibration_tick(k * 1e-6)
    return time.perf_counter() - start
