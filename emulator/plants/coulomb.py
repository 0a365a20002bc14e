"""The paper's eq. (1): viscous plus smooth Coulomb friction, the model the observer assumes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from emulator.plants.base import PlantState
from emulator.plants.expint import scalar_step


@dataclass(frozen=True)
class CoulombParams:
    """``J x2' = torque - viscous x2 - coulomb tanh(vartheta x2)``."""

    viscous: float = 0.4
    coulomb: float = 1.0
    vartheta: float = 100.0
    inertia: float = 1.0


class CoulombPlant(PlantState):
    """Eq. (1) stepped by the exponential Rosenbrock-Euler method."""

    STATES = 2

    def __init__(self, params: CoulombParams | None = None) -> None:
        super().__init__()
        self.params = params or CoulombParams()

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
