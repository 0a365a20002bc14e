"""Observer of Proposition 3 for the hydro-mechanical system of Section 4.

Plant: ``x2' = a1 x3 - th1 x2 - th2 tanh(v x2)``, ``x3' = -a2 x2 - a3 x3 + u`` with known
``a1, a2, a3``.  The observer adds ``x3hat' = -a2 x2hat - a3 x3hat + u`` and replaces ``u``
by ``a1 x3hat`` in the speed estimate.  The sampled update keeps the construction of
:mod:`drive.core.observer` (the unmeasured speed enters only through the measured
increment) and integrates the linear ``x3hat`` exactly with ``u`` and ``x2hat`` held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drive.core.observer import FrictionObserver, ObserverParams, ObserverState
from drive.errors import ConfigError


@dataclass(frozen=True)
class HydraulicCoefficients:
    """Known coefficients ``a1, a2, a3 > 0`` of the hydro-mechanical model (eq. 26)."""

    a1: float = 10.0
    a2: float = 1.0
    a3: float = 5.0

    def __post_init__(self) -> None:
        for name in ("a1", "a2", "a3"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ConfigError(f"hydraulic {name} must be a finite number > 0, got {value!r}")


def k1_min(coeffs: HydraulicCoefficients, theta2_bound: float, vartheta: float) -> float:
    """Smallest observer gain for which the proof of Proposition 3 holds.

    The proof needs ``alpha_2 = v (k1 + th1) + th2 v^2 - th2^2 v^2 / 2 - alpha_1^2 a2^2 / 2 > 0``
    with the Lyapunov weight ``alpha_1 > 1 / a1``.  Taking ``th1 -> 0`` and
    ``alpha_1 -> 1 / a1``, and the worst ``th2`` in ``[0, theta2_bound]`` (the expression is
    convex in ``th2``, so an end point), gives the bound returned here.
    """
    if not (theta2_bound > 0.0 and math.isfinite(theta2_bound)):
        raise ConfigError(f"theta2 bound must be a finite number > 0, got {theta2_bound!r}")
    v = vartheta
    worst = max(0.0, v * v * theta2_bound * (0.5 * theta2_bound - 1.0))
    return (worst + 0.5 * (coeffs.a2 / coeffs.a1) ** 2) / v


class HydraulicObserver(FrictionObserver):
    """Sampled-data observer of speed, load pressure and friction (Proposition 3)."""

    __slots__ = ("_dt", "_e", "_i0", "_i1", "coeffs", "x3hat")

    def __init__(
        self,
        params: ObserverParams,
        coeffs: HydraulicCoefficients,
        theta2_bound: float,
        state: ObserverState | None = None,
        x3hat: float = 0.0,
    ) -> None:
        minimum = k1_min(coeffs, theta2_bound, params.vartheta)
        if params.k1 < minimum:
            raise ConfigError(
                f"observer k1 = {params.k1:g} is below k1_min = {minimum:.6g} "
                f"required by Proposition 3 for theta2 <= {theta2_bound:g}"
            )
        super().__init__(params, state)
        self.coeffs = coeffs
        self.x3hat = x3hat
        self._dt = -1.0
        self._e = self._i0 = self._i1 = 0.0

    def _cache(self, dt: float) -> None:
        a3 = self.coeffs.a3
        self._dt = dt
        self._e = math.exp(-a3 * dt)
        self._i0 = -math.expm1(-a3 * dt) / a3  # integral of exp(-a3 s) over the sample
        self._i1 = (dt - self._i0) / a3  # integral of (1 - exp(-a3 s)) / a3

    def update(self, dy: float, u: float, dt: float) -> None:
        if dt != self._dt:
            self._cache(dt)
        c = self.coeffs
        x2 = self.x2hat
        x3 = self.x3hat
        drive = u - c.a2 * x2  # input of the x3hat equation, held over the sample
        x3_integral = x3 * self._i0 + drive * self._i1
        tv = self.tanh_x2hat
        w = dt * x2 - dy
        new = x2 + c.a1 * x3_integral - dt * (self.theta1_hat * x2 + self.theta2_hat * tv) - self.k1 * w
        self.x2hat = new
        self.tanh_x2hat = math.tanh(self.vartheta * new)
        self.x3hat = x3 * self._e + drive * self._i0
        vw = self.vartheta * w
        self.theta1_hat += vw * x2
        self.theta2_hat += vw * tv

    def is_finite(self) -> bool:
        return super().is_finite() and math.isfinite(self.x3hat)

    def acceleration(self, u: float) -> float:
        """The model's acceleration: the load pressure drives the speed, not ``u``."""
        return FrictionObserver.acceleration(self, self.coeffs.a1 * self.x3hat)
