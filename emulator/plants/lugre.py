"""The LuGre friction model of the paper's simulations (Canudas de Wit et al.), Table 1."""

from __future__ import annotations

import math
from collections.abc import Sequence

from drive.settings.plant import LuGreFriction
from emulator.plants.base import PlantState
from emulator.plants.expint import pair_step


class LuGrePlant(PlantState):
    """``J x2' = torque - sigma0 z - sigma1 z' - sigma2 x2``, ``z' = x2 - sigma0 |x2| z / g(x2)``.

    The bristle state ``z`` is stiff (poles near ``-sigma0 |x2| / g``) and the stick phase
    rings near ``sqrt(sigma0 / J)`` = 316 rad/s.  Each step is one exponential
    Rosenbrock-Euler step of ``(x2, z)`` with the exact Jacobian, so a 1 ms step stays
    stable and, against a tight-tolerance Radau solution, accurate to about 0.05 % of the
    speed amplitude in stick-slip (``tests/test_plants.py``).
    """

    def __init__(self, params: LuGreFriction | None = None, inertia: float = 1.0) -> None:
        """``params``: the friction, as the settings state it (Table 1 by default);
        ``inertia``: kg m^2 (the paper's 1, lumped into the input)."""
        super().__init__()
        self.params = p = params or LuGreFriction()
        self.inertia = inertia
        # what step() reads of the (frozen) parameters, in one tuple: it runs every sample
        self._step_constants = (
            p.sigma0,
            p.sigma1,
            p.sigma2,
            p.fc,
            p.fs - p.fc,
            p.vs,
            p.vs * p.vs,
            1.0 / inertia,
        )
        self._dt = 0.0  # the step last asked for, and the substeps it takes
        self._substeps = 1

    @property
    def bristle(self) -> float:
        """Mean bristle deflection ``z``."""
        return self._x3

    def nominal_friction(self) -> tuple[float, float]:
        p = self.params
        return p.sigma2 / self.inertia, p.fc / self.inertia

    def friction(self) -> float:
        """Friction force ``sigma0 z + sigma1 z' + sigma2 x2`` in the current state."""
        p = self.params
        v, z = self._x2, self._x3
        zd = v - p.sigma0 * abs(v) * z / self._g(v)
        return p.sigma0 * z + p.sigma1 * zd + p.sigma2 * v

    def _g(self, v: float) -> float:
        p = self.params
        return p.fc + (p.fs - p.fc) * math.exp(-((v / p.vs) ** 2))

    def derivative(self, state: Sequence[float], torque: float) -> list[float]:
        p = self.params
        v, z = state[1], state[2]
        zd = v - p.sigma0 * abs(v) * z / self._g(v)
        return [v, (torque - p.sigma2 * v - p.sigma1 * zd - p.sigma0 * z) / self.inertia, zd]

    def step(self, torque: float, dt: float) -> None:
        """Advance ``dt``, in as many equal steps as the bristles' damping needs: ``sigma1 /
        J`` is the fast pole of the stick phase, and a light axis (``J`` = 1e-3 with Table 1's
        ``sigma1``: 3e5 1/s) is stepped within four of its time constants a step."""
        if dt != self._dt:
            self._dt = dt
            self._substeps = max(1, math.ceil(self.params.sigma1 * dt / (4.0 * self.inertia)))
        n = self._substeps
        if n == 1:
            self._step(torque, dt)
            return
        h = dt / n
        for _ in range(n):
            self._step(torque, h)

    def _step(self, torque: float, dt: float) -> None:
        s0, s1, s2, fc, rise, vs, vs2, inv_j = self._step_constants
        v, z = self._x2, self._x3
        ratio = v / vs
        stribeck = rise * math.exp(-(ratio * ratio))
        g = fc + stribeck
        av = abs(v)
        sgn = (v > 0.0) - (v < 0.0)
        a = s0 * av / g
        zd = v - a * z
        # Jacobian of z' = v - s0 |v| z / g(v): d/dz = -a, d/dv below
        dg = -2.0 * v / vs2 * stribeck
        fv = 1.0 - s0 * z * (sgn - av * dg / g) / g
        f1 = (torque - s2 * v - s1 * zd - s0 * z) * inv_j
        dv, dz, iv = pair_step(-(s2 + s1 * fv) * inv_j, (s1 * a - s0) * inv_j, fv, -a, f1, zd, dt)
        self._x1 += v * dt + iv
        self._x2 = v + dv
        self._x3 = z + dz
