"""The paper's eq. (1): viscous plus smooth Coulomb friction, the model the observer assumes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from emulator.plants.expint import scalar_step


@dataclass(frozen=True)
class CoulombParams:
    """``J x2' = torque - viscous x2 - coulomb tanh(vartheta x2)``."""

    viscous: float = 0.4
    coulomb: float = 1.0
    vartheta: float = 100.0
    inertia: float = 1.0


class CoulombPlant:
    """Eq. (1) stepped by the exponential Rosenbrock-Euler method."""

    def __init__(self, params: CoulombParams | None = None) -> None:
        self.params = params or CoulombParams()
        self._x1 = 0.0
        self._x2 = 0.0

    @property
    def position(self) -> float:
        return self._x1

    @property
    def velocity(self) -> float:
        return self._x2

    def reset(self, position: float = 0.0, velocity: float = 0.0) -> None:
        self._x1 = position
        self._x2 = velocity

    def state(self) -> tuple[float, ...]:
        return (self._x1, self._x2)

    def set_state(self, state: Sequence[float]) -> None:
        self._x1, self._x2 = float(state[0]), float(state[1])

    def nominal_friction(self) -> tuple[float, float]:
        p = self.params
        return p.viscous / p.inertia, p.coulomb / p.inertia

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        p = self.params
        x2 = state[1]
        return [x2, (torque - p.viscous * x2 - p.coulomb * math.tanh(p.vartheta * x2)) / p.inertia]

    def step(self, torque: float, dt: float) -> None:
        p = self.params
        x2 = self._x2
        t = math.tanh(p.vartheta * x2)
        f = (torque - p.viscous * x2 - p.coulomb * t) / p.inertia
        jac = -(p.viscous + p.coulomb * p.vartheta * (1.0 - t * t)) / p.inertia
        dv, iv = scalar_step(jac, f, dt)
        self._x1 += x2 * dt + iv
        self._x2 = x2 + dv
