"""The hydro-mechanical system of the paper's Section 4 with the eq. (1) friction."""

from __future__ import annotations

import math
from collections.abc import Sequence

from drive.settings.plant import HydraulicSystem
from emulator.plants.base import PlantState
from emulator.plants.expint import pair_step


class HydraulicPlant(PlantState):
    """Cylinder position ``x1``, speed ``x2`` and load pressure ``x3``; input ``u`` (valve)."""

    def __init__(self, params: HydraulicSystem | None = None, inertia: float = 1.0) -> None:
        """``params``: the friction and the known coefficients, as the settings state them
        (the defaults of :class:`HydraulicCoefficients` are ours: the paper takes ``a1, a2,
        a3`` from Estrada et al. without numbers); ``inertia``: kg m^2."""
        super().__init__()
        self.params = p = params or HydraulicSystem()
        self.inertia = inertia
        self.coeffs = p.coefficients

    @property
    def pressure(self) -> float:
        return self._x3

    def nominal_friction(self) -> tuple[float, float]:
        p = self.params
        return p.viscous / self.inertia, p.coulomb / self.inertia

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        p, c = self.params, self.coeffs
        x2, x3 = state[1], state[2]
        return [
            x2,
            (c.a1 * x3 - p.viscous * x2 - p.coulomb * math.tanh(p.vartheta * x2)) / self.inertia,
            -c.a2 * x2 - c.a3 * x3 + torque,
        ]

    def step(self, torque: float, dt: float) -> None:
        p, c = self.params, self.coeffs
        x2, x3 = self._x2, self._x3
        t = math.tanh(p.vartheta * x2)
        inv_j = 1.0 / self.inertia
        f2 = (c.a1 * x3 - p.viscous * x2 - p.coulomb * t) * inv_j
        f3 = -c.a2 * x2 - c.a3 * x3 + torque
        jac22 = -(p.viscous + p.coulomb * p.vartheta * (1.0 - t * t)) * inv_j
        d2, d3, i2 = pair_step(jac22, c.a1 * inv_j, -c.a2, -c.a3, f2, f3, dt)
        self._x1 += x2 * dt + i2
        self._x2 = x2 + d2
        self._x3 = x3 + d3
