"""Immersion-and-Invariance speed and friction observer (paper, Proposition 1).

The paper writes the observer with integral states ``x2I, th1I, th2I`` and proportional
maps ``x2P = k1 x1``, ``th1P = -vartheta x2hat^2 / (2 k1)``,
``th2P = -log cosh(vartheta x2hat) / k1``.  Substituting those maps, the estimates obey,
in continuous time::

    x2hat' = u - th1hat x2hat - th2hat tanh(v x2hat) - k1 (x2hat - x2)
    th1hat' = v x2hat            (x2hat - x2)
    th2hat' = v tanh(v x2hat)    (x2hat - x2)

which is the error dynamics of the proof (the unmeasured x2 enters linearly).  A
forward-Euler step of the integral states does not keep these: the proportional maps are
evaluated exactly at the new ``x2hat`` while their integral counterparts are linearised,
and the curvature of ``th2P`` (``v^2 / k1`` near zero speed) leaves a bias every step that
drives the estimates far from the continuous-time loop.

Over a sample ``[t_k, t_k + h]`` the integral of x2 is the measured position increment
``dy = y[k+1] - y[k]``, so the update below integrates the estimate dynamics with
``x2hat`` and the input held, and uses ``w = h x2hat - dy``, the exact integral of
``x2hat - x2`` under that hold.  Nothing is linearised in the unmeasured speed, and the
sampled loop lands on the continuous-time one (see ``tests/test_observer.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mypy_extensions import mypyc_attr

from drive.core.terms import PositionTerms
from drive.errors import ConfigError


def log_cosh(x: float) -> float:
    """``log(cosh(x))`` without overflow for large ``|x|``."""
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - math.log(2.0)


@dataclass(frozen=True)
class ObserverParams:
    """Tuning of the observer.

    Attributes:
        k1: Observer gain, ``k1 > 0``; larger is faster and noisier.
        vartheta: Slope of the ``tanh`` Coulomb model, the ``vartheta`` of eq. (1).
    """

    k1: float = 1.0
    vartheta: float = 100.0

    def __post_init__(self) -> None:
        if not (self.k1 > 0.0 and math.isfinite(self.k1)):
            raise ConfigError(f"observer k1 must be a finite number > 0, got {self.k1!r}")
        if not (self.vartheta > 0.0 and math.isfinite(self.vartheta)):
            raise ConfigError(f"observer vartheta must be a finite number > 0, got {self.vartheta!r}")


@dataclass
class ObserverState:
    """Estimates of speed and friction parameters (lumped with the inertia, as eq. 1)."""

    x2hat: float = 0.0
    theta1_hat: float = 0.0
    theta2_hat: float = 0.0


def paper_initial_state(params: ObserverParams, position: float) -> ObserverState:
    """The paper's initial conditions: all integral states zero at ``position``.

    This gives ``x2hat = k1 x1``, ``th1hat = -v x2hat^2 / (2 k1)`` and
    ``th2hat = -log cosh(v x2hat) / k1`` (about -9.3 for ``k1 = 1, x1 = 0.1``).
    """
    x2hat = params.k1 * position
    return ObserverState(
        x2hat=x2hat,
        theta1_hat=-params.vartheta * x2hat * x2hat / (2.0 * params.k1),
        theta2_hat=-log_cosh(params.vartheta * x2hat) / params.k1,
    )


def integral_states(
    params: ObserverParams, state: ObserverState, position: float
) -> tuple[float, float, float]:
    """The paper's integral states ``(x2I, th1I, th2I)`` that give ``state`` at ``position``.

    Setting the integral states to these values is how a user starts the paper's observer
    from chosen estimates.
    """
    k1, v = params.k1, params.vartheta
    x2 = state.x2hat
    return (
        x2 - k1 * position,
        state.theta1_hat + v * x2 * x2 / (2.0 * k1),
        state.theta2_hat + log_cosh(v * x2) / k1,
    )


@mypyc_attr(allow_interpreted_subclasses=True)  # subclassed by scripts and tests
class FrictionObserver:
    """Sampled-data I&I observer of speed, viscous and Coulomb friction.

    ``update`` is called once per sample with the measured position increment over the
    sample and the input ``u = torque / J`` that was actually applied during it.

    ``tanh_x2hat`` is ``tanh(vartheta x2hat)``, the regressor's second component, kept with
    the speed: the update, the model's acceleration, the law and the excitation monitor
    all need it at the same estimate, and it is computed once a sample.  Set the speed
    through :meth:`reset` or :meth:`set_speed`, which keep the two together.
    """

    __slots__ = ("k1", "params", "tanh_x2hat", "terms", "theta1_hat", "theta2_hat", "vartheta", "x2hat")

    def __init__(
        self, params: ObserverParams, state: ObserverState | None = None, terms: PositionTerms | None = None
    ) -> None:
        """``terms``: the position torques estimated too (:mod:`drive.core.terms`); their
        regressors are held by the caller at each sample's start (:meth:`PositionTerms.regress`)."""
        self.params = params
        self.k1 = params.k1
        self.vartheta = params.vartheta
        self.terms = terms
        self.reset(state or ObserverState())

    def reset(self, state: ObserverState) -> None:
        """Start again from ``state`` (the integral states follow from it)."""
        self.set_speed(state.x2hat)
        self.theta1_hat = state.theta1_hat
        self.theta2_hat = state.theta2_hat

    def set_speed(self, x2hat: float) -> None:
        """Put the speed estimate at ``x2hat`` (the friction estimates stay)."""
        self.x2hat = x2hat
        self.tanh_x2hat = math.tanh(self.vartheta * x2hat)

    @property
    def state(self) -> ObserverState:
        """The estimates now: speed (rad/s), viscous and Coulomb coefficients (per J)."""
        return ObserverState(self.x2hat, self.theta1_hat, self.theta2_hat)

    def update(self, dy: float, u: float, dt: float) -> None:
        """Advance one sample of length ``dt``.

        Args:
            dy: Measured position increment over the sample, ``y[k+1] - y[k]``.
            u: Input held over the sample (applied torque divided by the inertia).
            dt: Sample time in seconds.
        """
        x2 = self.x2hat
        tv = self.tanh_x2hat
        w = dt * x2 - dy  # integral of (x2hat - x2) over the sample, x2hat held
        terms = self.terms
        if terms is not None:  # the position's torques, held as the input is
            u = u - terms.held(u)
            terms.adapt(w)
        new = x2 + dt * (u - self.theta1_hat * x2 - self.theta2_hat * tv) - self.k1 * w
        self.x2hat = new
        self.tanh_x2hat = math.tanh(self.vartheta * new)
        vw = self.vartheta * w
        self.theta1_hat += vw * x2
        self.theta2_hat += vw * tv

    def is_finite(self) -> bool:
        """Whether every estimate is a finite number (a diverged observer is not)."""
        terms = 0.0 if self.terms is None else self.terms.largest()
        return math.isfinite(self.x2hat + self.theta1_hat + self.theta2_hat + terms)

    def acceleration(self, u: float) -> float:
        """The model's acceleration at the estimates with input ``u`` (torque / J) held."""
        a = u - self.theta1_hat * self.x2hat - self.theta2_hat * self.tanh_x2hat
        terms = self.terms
        return a if terms is None else a - terms.held(u)


def observer_derivative(
    params: ObserverParams, state: tuple[float, float, float], u: float, x2: float
) -> tuple[float, float, float]:
    """Continuous-time right-hand side of the estimates, for reference solutions.

    ``state`` is ``(x2hat, th1hat, th2hat)``; ``x2`` is the true speed, which only a
    simulation knows.
    """
    x2hat, th1, th2 = state
    tv = math.tanh(params.vartheta * x2hat)
    e = x2hat - x2
    return (
        u - th1 * x2hat - th2 * tv - params.k1 * e,
        params.vartheta * x2hat * e,
        params.vartheta * tv * e,
    )
