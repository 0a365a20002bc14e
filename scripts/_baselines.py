"""What users would pick instead of the paper's observer: speed estimators and PD loops.

Each estimator is stepped once per sample with the measured (quantised) position and
returns its speed estimate, so it can run on a recorded position stream or inside a
closed loop.  Used by ``scripts/bench.py`` only; the package does not ship them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drive.core.encoder import counts_to_position, position_to_counts
from drive.core.reference import Chirp
from emulator.plants import LuGrePlant


class BackwardDifference:
    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.last: float | None = None

    def __call__(self, y: float) -> float:
        v = 0.0 if self.last is None else (y - self.last) / self.dt
        self.last = y
        return v


class FilteredDifference:
    """Backward difference through a first-order low-pass of time constant ``tau``."""

    def __init__(self, dt: float, tau: float) -> None:
        self.bd = BackwardDifference(dt)
        self.a = dt / (tau + dt)
        self.v = 0.0

    def __call__(self, y: float) -> float:
        self.v += self.a * (self.bd(y) - self.v)
        return self.v


class TrackingPLL:
    """The position PLL of common drive firmware: ``kp = 2 bw``, ``ki = bw^2``."""

    def __init__(self, dt: float, bandwidth: float) -> None:
        self.dt = dt
        self.kp = 2.0 * bandwidth
        self.ki = bandwidth * bandwidth
        self.p: float | None = None
        self.v = 0.0

    def __call__(self, y: float) -> float:
        if self.p is None:
            self.p = y
        self.p += self.dt * self.v
        err = y - self.p
        self.p += self.dt * self.kp * err
        self.v += self.dt * self.ki * err
        return self.v


class LevantDifferentiator:
    """Levant's first-order robust exact differentiator (super-twisting), explicit Euler.

    ``L`` bounds the second derivative of the position; lambda1 = 1.5, lambda0 = 1.1.
    """

    def __init__(self, dt: float, lipschitz: float) -> None:
        self.dt = dt
        self.k1 = 1.5 * math.sqrt(lipschitz)
        self.k0 = 1.1 * lipschitz
        self.z0: float | None = None
        self.z1 = 0.0

    def __call__(self, y: float) -> float:
        if self.z0 is None:
            self.z0 = y
        e = self.z0 - y
        s = math.copysign(1.0, e) if e else 0.0
        self.z0 += self.dt * (-self.k1 * math.sqrt(abs(e)) * s + self.z1)
        self.z1 += self.dt * (-self.k0 * s)
        return self.z1


Estimator = Callable[[float], float]

FAMILIES: dict[str, tuple[str, list[float], Callable[[float, float], Estimator]]] = {
    "backward difference": ("-", [0.0], lambda dt, _: BackwardDifference(dt)),
    "backward difference + low-pass": (
        "tau [ms]",
        [0.5, 1.0, 2.0, 5.0, 10.0, 20.0],
        lambda dt, p: FilteredDifference(dt, p * 1e-3),
    ),
    "PLL (kp = 2 bw, ki = bw^2)": (
        "bw [rad/s]",
        [50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0],
        lambda dt, p: TrackingPLL(dt, p),
    ),
    "Levant differentiator": (
        "L [rad/s^3]",
        [3.0, 10.0, 30.0, 100.0, 300.0, 1000.0],
        lambda dt, p: LevantDifferentiator(dt, p),
    ),
}


def run_estimator(make: Callable[[], Estimator], y: np.ndarray) -> np.ndarray:
    est = make()
    return np.fromiter((est(float(v)) for v in y), dtype=float, count=y.size)


@dataclass(frozen=True)
class PDLoop:
    """PD tracking on an estimated speed, with or without a fixed friction feed-forward."""

    alpha1: float = 100.0
    alpha2: float = 100.0
    feedforward: tuple[float, float] | None = None  # (viscous, Coulomb) at nominal values
    vartheta: float = 100.0
    limit: float = 100.0

    def run(self, estimator: Estimator, duration: float, dt: float, bits: int) -> dict[str, np.ndarray]:
        ref = Chirp()
        plant = LuGrePlant()
        plant.reset(0.1, 0.5)
        n = round(duration / dt)
        e = np.empty(n)
        for k in range(n):
            y = counts_to_position(position_to_counts(plant.position, bits), bits)
            v = estimator(y)
            r, rd, rdd = ref(k * dt)
            u = rdd - self.alpha1 * (y - r) - self.alpha2 * (v - rd)
            if self.feedforward is not None:
                u += self.feedforward[0] * v + self.feedforward[1] * math.tanh(self.vartheta * v)
            u = max(-self.limit, min(self.limit, u))
            e[k] = r - plant.position
            plant.step(u, dt)
        return {"t": np.arange(n) * dt, "e": e}
