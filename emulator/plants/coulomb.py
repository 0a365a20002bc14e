"""The paper's eq. (1): viscous plus smooth Coulomb friction, the model the observer assumes."""

from __future__ import annotations

import math
from collections.abc import Sequence

from drive.settings.plant import CoulombFriction
from emulator.plants.base import PlantState
from emulator.plants.expint import scalar_step


class CoulombPlant(PlantState):
    """Eq. (1) stepped by the exponential Rosenbrock-Euler method."""

    STATES = 2

    def __init__(self, params: CoulombFriction | None = None, inertia: float = 1.0) -> None:
        """``params``: the friction, as the settings state it (the paper's by default);
        ``inertia``: kg m^2 (the paper's 1, lumped into the input)."""
        super().__init__()
        self.params = p = params or CoulombFriction()
        self.inertia = inertia
        # what each step reads, as the plant's own floats (the settings' class is interpreted)
        self._viscous, self._coulomb, self._vartheta = p.viscous, p.coulomb, p.vartheta

    def nominal_friction(self) -> tuple[float, float]:
        return self._viscous / self.inertia, self._coulomb / self.inertia

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        x2 = state[1]
        return [
            x2,
            (torque - self._viscous * x2 - self._coulomb * math.tanh(self._vartheta * x2)) / self.inertia,
        ]

    def step(self, torque: float, dt: float) -> None:
        b, c, v, j = self._viscous, self._coulomb, self._vartheta, self.inertia
        x2 = self._x2
        t = math.tanh(v * x2)
        f = (torque - b * x2 - c * t) / j
        jac = -(b + c * v * (1.0 - t * t)) / j
        dv, iv = scalar_step(jac, f, dt)
        self._x1 += x2 * dt + iv
        self._x2 = x2 + dv
