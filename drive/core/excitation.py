"""Excitation monitor for Assumption 1.

Tracks ``M = integral of phi phi^T`` over a moving window, ``phi = (x2hat, tanh(v x2hat))``,
and reports its smallest eigenvalue: near zero, the parameter estimates are not being
informed and should not be trusted.

The window slides by blocks (``block`` samples, 10 ms at 1 kHz by default): per sample only
the current block's three sums grow, which keeps the monitor cheap on the tick; the window
is the last ``blocks`` complete blocks plus the samples of the current one.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from drive.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np


class ExcitationMonitor:
    """Moving-window integral of ``phi phi^T`` over about ``window`` seconds at step ``dt``."""

    __slots__ = (
        "_b11",
        "_b12",
        "_b22",
        "_block",
        "_count",
        "_i",
        "_s11",
        "_s12",
        "_s22",
        "c11",
        "c12",
        "c22",
        "dt",
        "vartheta",
    )

    def __init__(self, window: float, dt: float, vartheta: float, block: int = 10) -> None:
        if not (window > 0.0 and dt > 0.0 and block >= 1):
            raise ConfigError(f"excitation window and dt must be > 0, got {window!r}, {dt!r}")
        blocks = max(1, round(window / (dt * block)))
        self.dt = dt
        self.vartheta = vartheta
        self._block = block
        self._b11 = [0.0] * blocks  # sums of the complete blocks in the window
        self._b12 = [0.0] * blocks
        self._b22 = [0.0] * blocks
        self._s11 = self._s12 = self._s22 = 0.0  # their totals
        self._i = 0
        self._count = 0
        self.c11 = self.c12 = self.c22 = 0.0  # the block being filled

    def update(self, x2hat: float, tanh_x2hat: float | None = None) -> None:
        """Add the sample at speed ``x2hat``; ``tanh_x2hat``, ``tanh(vartheta x2hat)`` if the
        caller has it (the observer keeps it)."""
        t = math.tanh(self.vartheta * x2hat) if tanh_x2hat is None else tanh_x2hat
        self.c11 += x2hat * x2hat
        self.c12 += x2hat * t
        self.c22 += t * t
        self._count += 1
        if self._count == self._block:
            self._roll()

    def _roll(self) -> None:
        i = self._i
        self._s11 += self.c11 - self._b11[i]
        self._s12 += self.c12 - self._b12[i]
        self._s22 += self.c22 - self._b22[i]
        self._b11[i], self._b12[i], self._b22[i] = self.c11, self.c12, self.c22
        self._i = i = (i + 1) % len(self._b11)
        if i == 0:  # once per window, re-add exactly: round-off never accumulates
            self._s11 = math.fsum(self._b11)
            self._s12 = math.fsum(self._b12)
            self._s22 = math.fsum(self._b22)
        self.c11 = self.c12 = self.c22 = 0.0
        self._count = 0

    @property
    def block(self) -> int:
        """Samples a block."""
        return self._block

    @property
    def blocks(self) -> int:
        """Complete blocks in the window."""
        return len(self._b11)

    @property
    def level(self) -> float:
        """Smallest eigenvalue of the windowed matrix (0 while nothing has moved)."""
        dt = self.dt
        m11 = (self._s11 + self.c11) * dt
        m12 = (self._s12 + self.c12) * dt
        m22 = (self._s22 + self.c22) * dt
        d = math.hypot(0.5 * (m11 - m22), m12)
        return max(0.0, 0.5 * (m11 + m22) - d)


def level_series(x2hat: np.ndarray, window: float, dt: float, vartheta: float, block: int = 10) -> np.ndarray:
    """:attr:`ExcitationMonitor.level` after each sample of a whole ``x2hat`` series, at
    once: the monitor's window of blocks, its sums from cumulative sums (equal to the
    monitor's running sums to rounding), for a record made after the run."""
    import numpy as np  # here: the controller's own process never needs it (12 MiB resident)

    probe = ExcitationMonitor(window, dt, vartheta, block)
    blocks = probe.blocks
    tv = np.tanh(vartheta * x2hat)
    sums = []
    for a, b in ((x2hat, x2hat), (x2hat, tv), (tv, tv)):
        s = np.empty(a.size + 1)
        s[0] = 0.0
        np.cumsum(a * b, out=s[1:])
        sums.append(s)
    count = np.arange(1, x2hat.size + 1)  # updates so far, after each sample
    start = np.maximum(0, count // block - blocks) * block
    m11, m12, m22 = ((s[1:] - s[start]) * dt for s in sums)
    d = np.hypot(0.5 * (m11 - m22), m12)
    level: np.ndarray = np.maximum(0.0, 0.5 * (m11 + m22) - d)
    return level
