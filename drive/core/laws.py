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
    """Target error dynamics ``e1'' + alpha2 e1' + alpha1 e1 + alpha0 z = 0``, ``z' = e1``.

    The paper's ``alpha1 = alpha2 = 100`` (and no integral, ``alpha0 = 0``) place the poles
    near -1.01 and -98.99 (its text says -98 and -10, which these gains do not give);
    :meth:`from_poles` takes poles instead, :meth:`from_bandwidth` three at ``-w`` with the
    integral of the error: a torque no term models then leaves no error in steady state.
    """

    alpha1: float = 100.0
    alpha2: float = 100.0
    alpha0: float = 0.0

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ConfigError(f"tracking gain {name} must be a finite number > 0, got {value!r}")
        if not (self.alpha0 >= 0.0 and math.isfinite(self.alpha0)):
            raise ConfigError(f"tracking gain alpha0 must be a finite number >= 0, got {self.alpha0!r}")
        if self.alpha0 >= self.alpha1 * self.alpha2:  # Routh-Hurwitz for s^3 + a2 s^2 + a1 s + a0
            raise ConfigError(
                f"tracking gain alpha0 {self.alpha0:g} must be below alpha1 alpha2 "
                f"({self.alpha1 * self.alpha2:g}), else the error dynamics are unstable"
            )

    @classmethod
    def from_bandwidth(cls, w: float) -> TrackingGains:
        """Three poles at ``-w`` (rad/s), the error's integral among the states: ``(s + w)^3``."""
        if not (w > 0.0 and math.isfinite(w)):
            raise ConfigError(f"bandwidth must be a finite number > 0, got {w!r}")
        return cls(alpha1=3.0 * w * w, alpha2=3.0 * w, alpha0=w * w * w)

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

    def poles(self) -> tuple[complex, ...]:
        """The roots of ``s^2 + alpha2 s + alpha1`` (with the integral: of ``s^3 + alpha2 s^2 +
        alpha1 s + alpha0``): the tracking error's own dynamics."""
        if self.alpha0:
            import numpy  # a report's, not the tick's: the loop runs without numpy

            roots = numpy.roots([1.0, self.alpha2, self.alpha1, self.alpha0])
            return tuple(complex(root) for root in sorted(roots, key=lambda z: -z.real))
        d = cmath.sqrt(self.alpha2 * self.alpha2 - 4.0 * self.alpha1)
        return (-self.alpha2 + d) / 2.0, (-self.alpha2 - d) / 2.0


class MechanicalLaw:
    """Eq. (22): ``u = th1 x2hat + th2 tanh(v x2hat) + r'' - a1 e1 - a2 (x2hat - r')``, less
    ``a0 z`` (``z`` the error's integral) with an integral, plus the observer's estimate of
    the position's torques (load, gravity, cogging) where it has them."""

    __slots__ = ("alpha0", "alpha1", "alpha2", "gains", "paper")

    def __init__(self, gains: TrackingGains, terms: bool = False) -> None:
        """``terms``: whether the observer estimates position terms (the law cancels them)."""
        self.gains = gains
        self.alpha0 = gains.alpha0
        self.alpha1 = gains.alpha1
        self.alpha2 = gains.alpha2
        self.paper = not (terms or gains.alpha0)  # eq. (22) alone, read once a sample

    def __call__(
        self, obs: FrictionObserver, y: float, r: float, rd: float, rdd: float, z: float = 0.0
    ) -> float:
        x2 = obs.x2hat
        friction = obs.theta1_hat * x2 + obs.theta2_hat * obs.tanh_x2hat
        u = friction + rdd - self.alpha1 * (y - r) - self.alpha2 * (x2 - rd)
        if self.paper:  # the paper's sum untouched: bit for bit
            return u
        u -= self.alpha0 * z
        terms = obs.terms
        if terms is not None:
            u = terms.command(u + terms.torque(y))
        return u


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

    def __call__(
        self, obs: FrictionObserver, y: float, r: float, rd: float, rdd: float, z: float = 0.0
    ) -> float:
        if not isinstance(obs, HydraulicObserver):
            raise UsageError("HydraulicLaw needs a HydraulicObserver")
        c = self.coeffs
        x3_ref = self.mechanical(obs, y, r, rd, rdd, z) / c.a1
        return c.a2 * obs.x2hat + c.a3 * obs.x3hat + self.pressure_gain * (x3_ref - obs.x3hat)


RATE_SHARE = 0.3  # w h: the bandwidth's share of the sample rate (a sampled loop holds to ~0.5)
NOISE_SHARE = 0.02  # of the torque limit, what one count of position noise may command
# a sine spends 3.2 % of its period where its speed is under 5 % of its peak: its reversals
REVERSAL_SHARE = 2.0 * math.asin(0.05) / math.pi
STICTION_GAIN = 3.0  # k1 over w at most, where a breakaway asks for more
OBSERVER_RATE_SHARE = 0.6  # k1 h at most: the update's pole on x2hat, 1 - k1 h, stays in (0, 1)


def axis_bandwidth(dt: float, count: float, inertia: float, torque_limit: float, delay: int = 0) -> float:
    """The tracking bandwidth (rad/s, three poles at ``-w`` with the integral) an axis allows:

    - the rate: ``w h`` at most :data:`RATE_SHARE`, ``w (1 + delay) h`` where the drive
      takes a command ``delay`` samples late (the lag's phase ``w delay h`` stays small);
    - the encoder: one count ``q`` of error commands ``J alpha1 q = 3 J w^2 q``, kept within
      :data:`NOISE_SHARE` of the torque limit, so the counts' noise stays small in the torque.

    The observer's ``k1`` is then ``w`` too, its speed error settling as fast as the law's
    (:func:`observer_gain` raises it for a static friction).
    """
    by_rate = RATE_SHARE / (dt * (1 + delay))
    by_noise = math.sqrt(NOISE_SHARE * torque_limit / (3.0 * inertia * count))
    return min(by_rate, by_noise)


def observer_gain(
    w: float, dt: float, count: float, inertia: float, coulomb: float, breakaway: float
) -> float:
    """The observer's ``k1`` for an axis of bandwidth ``w``: ``w``, raised where the axis
    breaks away at a torque well above its Coulomb friction (``breakaway``, N m; NaN: not
    measured).

    The model's ``tanh`` has no static friction: at each reversal the friction steps by
    ``s = breakaway - coulomb`` beyond it, an acceleration ``d = s / J`` the observer learns
    of through ``k1`` alone, its speed off by about ``d / k1`` for the :data:`REVERSAL_SHARE`
    of the time the axis spends there.  The counts' noise through the observer is about
    ``q k1 / sqrt(12)`` at all times.  Their mean squares are equal at ``k1 = (12 c d^2 /
    q^2)^(1/4)``, kept within ``w`` and :data:`STICTION_GAIN` ``w``, and ``k1 h`` within
    :data:`OBSERVER_RATE_SHARE`.
    """
    d = (breakaway - coulomb) / inertia
    if not d > 0.0:  # NaN too: no breakaway measured
        return w
    balanced = (12.0 * REVERSAL_SHARE * d * d / (count * count)) ** 0.25
    return max(w, min(balanced, STICTION_GAIN * w, OBSERVER_RATE_SHARE / dt))
