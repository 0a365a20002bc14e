"""Certainty-equivalent tracking laws.

``MechanicalLaw`` is the paper's eq. (22).  ``HydraulicLaw`` is ours: the paper gives only
an observer for its Section 4, so a cascade places the load pressure where eq. (22) would
place the input.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

from drive.core.hydraulic_observer import HydraulicCoefficients, HydraulicObserver
from drive.core.observer import FrictionObserver
from drive.errors import ConfigError, UsageError


@dataclass(frozen=True)
class TrackingGains:
    """Target error dynamics ``e1'' + alpha2 e1' + alpha1 e1 = 0``.

    The paper's ``alpha1 = alpha2 = 100`` place the poles near -1.01 and -98.99 (its text
    says -98 and -10, which these gains do not give); :meth:`from_poles` takes poles instead.
    """

    alpha1: float = 100.0
    alpha2: float = 100.0

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ConfigError(f"tracking gain {name} must be a finite number > 0, got {value!r}")

    @classmethod
    def from_poles(cls, p1: complex, p2: complex) -> TrackingGains:
        """Gains whose closed-loop poles are ``p1, p2`` (stable: real parts < 0).

        Complex poles must come as a conjugate pair.
        """
        total = p1 + p2
        product = p1 * p2
        if abs(complex(total).imag) > 1e-9 or abs(complex(product).imag) > 1e-9:
            raise ConfigError(f"poles {p1}, {p2} must be real or a conjugate pair")
        if complex(p1).real >= 0 or complex(p2).real >= 0:
            raise ConfigError(f"poles {p1}, {p2} must have negative real parts")
        return cls(alpha1=complex(product).real, alpha2=-complex(total).real)

    def poles(self) -> tuple[complex, complex]:
        """The roots of ``s^2 + alpha2 s + alpha1``: the tracking error's own dynamics."""
        d = cmath.sqrt(self.alpha2 * self.alpha2 - 4.0 * self.alpha1)
        return (-self.alpha2 + d) / 2.0, (-self.alpha2 - d) / 2.0


class MechanicalLaw:
    """Eq. (22): ``u = th1 x2hat + th2 tanh(v x2hat) + r'' - a1 e1 - a2 (x2hat - r')``."""

    __slots__ = ("alpha1", "alpha2", "gains")

    def __init__(self, gains: TrackingGains) -> None:
        self.gains = gains
        self.alpha1 = gains.alpha1
        self.alpha2 = gains.alpha2

    def __call__(self, obs: FrictionObserver, y: float, r: float, rd: float, rdd: float) -> float:
        x2 = obs.x2hat
        friction = obs.theta1_hat * x2 + obs.theta2_hat * obs.tanh_x2hat
        return friction + rdd - self.alpha1 * (y - r) - self.alpha2 * (x2 - rd)


class HydraulicLaw:
    """Cascade for the hydro-mechanical system: eq. (22) sets a desired ``a1 x3``.

    ``x3_ref = (eq. 22 with the plant's friction estimates) / a1``, and the input cancels
    the known ``x3`` dynamics and closes a pressure loop of bandwidth ``pressure_gain``
    on the estimate ``x3hat``.
    """

    __slots__ = ("coeffs", "mechanical", "pressure_gain")

    def __init__(
        self, gains: TrackingGains, coeffs: HydraulicCoefficients, pressure_gain: float = 300.0
    ) -> None:
        if not (pressure_gain > 0.0 and math.isfinite(pressure_gain)):
            raise ConfigError(f"pressure_gain must be a finite number > 0, got {pressure_gain!r}")
        self.mechanical = MechanicalLaw(gains)
        self.coeffs = coeffs
        self.pressure_gain = pressure_gain

    def __call__(self, obs: FrictionObserver, y: float, r: float, rd: float, rdd: float) -> float:
        if not isinstance(obs, HydraulicObserver):
            raise UsageError("HydraulicLaw needs a HydraulicObserver")
        c = self.coeffs
        x3_ref = self.mechanical(obs, y, r, rd, rdd) / c.a1
        return c.a2 * obs.x2hat + c.a3 * obs.x3hat + self.pressure_gain * (x3_ref - obs.x3hat)
