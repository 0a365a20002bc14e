"""Excitation monitor for Assumption 1.

Tracks ``M(t) = integral over [t - T, t] of phi phi^T``, ``phi = (x2hat, tanh(v x2hat))``,
and reports its smallest eigenvalue: near zero, the parameter estimates are not being
informed and should not be trusted.
"""

from __future__ import annotations

import math


class ExcitationMonitor:
    """Moving-window integral of ``phi phi^T`` over ``window`` seconds at sample time ``dt``."""

    __slots__ = ("_buf", "_i", "_n", "_since_resync", "dt", "m11", "m12", "m22", "vartheta")

    def __init__(self, window: float, dt: float, vartheta: float) -> None:
        if not (window > 0.0 and dt > 0.0):
            raise ValueError(f"excitation window and dt must be > 0, got {window!r}, {dt!r}")
        self._n = max(1, round(window / dt))
        self.dt = dt
        self.vartheta = vartheta
        self._buf = [(0.0, 0.0, 0.0)] * self._n
        self._i = 0
        self._since_resync = 0
        self.m11 = self.m12 = self.m22 = 0.0

    def update(self, x2hat: float) -> None:
        t = math.tanh(self.vartheta * x2hat)
        new = (x2hat * x2hat * self.dt, x2hat * t * self.dt, t * t * self.dt)
        old = self._buf[self._i]
        self._buf[self._i] = new
        self._i = (self._i + 1) % self._n
        self.m11 += new[0] - old[0]
        self.m12 += new[1] - old[1]
        self.m22 += new[2] - old[2]
        self._since_resync += 1
        if self._since_resync >= self._n:  # bound the round-off of the running sums
            self._since_resync = 0
            self.m11 = math.fsum(b[0] for b in self._buf)
            self.m12 = math.fsum(b[1] for b in self._buf)
            self.m22 = math.fsum(b[2] for b in self._buf)

    @property
    def level(self) -> float:
        """Smallest eigenvalue of the windowed matrix (0 while the window is empty)."""
        half_trace = 0.5 * (self.m11 + self.m22)
        d = math.hypot(0.5 * (self.m11 - self.m22), self.m12)
        return max(0.0, half_trace - d)
