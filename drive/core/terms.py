"""The torques a real axis adds that depend on its position alone, estimated with the speed.

A constant load, gravity ``m g l sin(x - x0)`` and cogging ``sum a_k sin(k N x) + b_k
cos(k N x)`` are linear in unknown parameters once the position is measured::

    x2' = u - th1 x2 - th2 tanh(v x2) - sum_j thj psi_j(x1)

with ``psi = (1; sin x1, cos x1; sin kNx1, cos kNx1 ...)`` (gravity's amplitude and offset
are those of ``a sin x + b cos x``).  The observer of :mod:`drive.core.observer` takes them
into its model, and each estimate moves as the friction's do, ``thj' = gamma psi_j (x2hat -
x2)``: with ``V = e^2 / 2 + sum thj~^2 / (2 gamma)`` the terms' contributions to ``V'``
cancel exactly, since ``psi`` is a function of the measured position, not of the speed, and
Proposition 1's ``V' <= -k1 e^2`` stands (``docs/real-axes.md``).  Over a sample the
regressors are held at the position the sample started from, as the input is; the
estimates, like the friction's, are per unit inertia (rad/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drive.errors import ConfigError


@dataclass(frozen=True)
class AxisTerms:
    """Which position torques the observer estimates and how fast.

    Attributes:
        load: A constant torque (regressor 1).
        gravity: ``m g l sin(x - x0)``, as ``a sin x + b cos x`` (x in rad at the load).
        cogging_periods: ``N``, cogging periods a revolution; 0: no cogging terms.
        cogging_harmonics: How many harmonics ``k = 1..K`` of ``N`` are estimated.
        gain: ``gamma``, the estimates' adaptation gain.
        torque_gain: The torque constant's error ``d``: the axis applies ``(1 + d)`` times
            the command (regressor ``-u``, its gain ``gamma`` over the input's scale squared).
        initial: The estimates' start, in the order of :meth:`names` (empty: all 0).
    """

    load: bool = False
    gravity: bool = False
    cogging_periods: int = 0
    cogging_harmonics: int = 1
    gain: float = 1000.0
    torque_gain: bool = False
    initial: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not (self.gain > 0.0 and math.isfinite(self.gain)):
            raise ConfigError(f"terms gain must be a finite number > 0, got {self.gain!r}")
        if self.cogging_periods < 0 or self.cogging_harmonics < 1:
            raise ConfigError(
                f"terms: cogging_periods {self.cogging_periods} must be >= 0 and cogging_harmonics "
                f"{self.cogging_harmonics} >= 1"
            )
        if self.initial and len(self.initial) != len(self.names()):
            raise ConfigError(f"terms: {len(self.initial)} initial estimates for the terms {self.names()}")

    @property
    def any(self) -> bool:
        return self.load or self.gravity or self.cogging_periods > 0 or self.torque_gain

    def names(self) -> list[str]:
        """The estimates' names, in their order."""
        out = ["load"] if self.load else []
        if self.gravity:
            out += ["gravity_sin", "gravity_cos"]
        for k in range(1, self.cogging_periods and self.cogging_harmonics + 1):
            out += [f"cogging{k}_sin", f"cogging{k}_cos"]
        return out + (["torque_gain"] if self.torque_gain else [])

    def said(self, estimates: list[float], inertia: float) -> dict[str, float]:
        """The estimates by name, in N m (the torque gain as the ratio the axis applies), as a
        run's summary and ``drive tune`` give them."""
        out = {name: inertia * value for name, value in zip(self.names(), estimates, strict=True)}
        if self.torque_gain:
            out["torque_gain"] = 1.0 + estimates[-1]
        return out


class PositionTerms:
    """The estimates of :class:`AxisTerms` and their regressors at a position."""

    __slots__ = (
        "at",
        "estimates",
        "gain",
        "gain_at",
        "gravity",
        "harmonics",
        "input_gain",
        "load",
        "periods",
        "positional",
        "psi",
    )

    def __init__(self, terms: AxisTerms, input_scale: float = 1.0) -> None:
        """``input_scale``: the input's scale (the torque limit over the inertia, rad/s^2):
        the torque gain's estimate moves by ``gamma / scale^2`` so that it is unitless."""
        self.load = terms.load
        self.gravity = terms.gravity
        self.periods = float(terms.cogging_periods)
        self.harmonics = terms.cogging_harmonics if terms.cogging_periods else 0
        self.gain = terms.gain
        n = len(terms.names())
        self.positional = n - 1 if terms.torque_gain else n  # the position's terms come first
        self.gain_at = n - 1 if terms.torque_gain else -1
        self.input_gain = terms.gain / (input_scale * input_scale)
        # per unit inertia, rad/s^2 (the torque gain's: unitless)
        self.estimates = list(terms.initial) or [0.0] * n
        self.psi = [0.0] * n  # the regressors at the position the sample started from
        self.at = [0.0] * n  # at the law's position (two buffers: no list made a sample)

    def regress(self, y: float) -> None:
        """Hold the observer's regressors at position ``y``."""
        self._fill(self.psi, y)

    def _fill(self, psi: list[float], y: float) -> None:
        i = 0
        if self.load:
            psi[0] = 1.0
            i = 1
        if self.gravity:
            psi[i] = math.sin(y)
            psi[i + 1] = math.cos(y)
            i += 2
        for k in range(1, self.harmonics + 1):
            phase = k * self.periods * y
            psi[i] = math.sin(phase)
            psi[i + 1] = math.cos(phase)
            i += 2

    def held(self, u: float) -> float:
        """``sum thj psi_j`` at the regressors held now and the input ``u`` (rad/s^2)."""
        if self.gain_at >= 0:
            self.psi[self.gain_at] = -u
        return self._dot(self.psi, len(self.psi))

    def _dot(self, psi: list[float], n: int) -> float:
        total = 0.0
        est = self.estimates
        for j in range(n):
            total += est[j] * psi[j]
        return total

    def adapt(self, vw: float) -> None:
        """``thj += gamma w psi_j`` (``vw``: ``w``, the sample's integral of ``x2hat - x2``)."""
        g = self.gain * vw
        est, psi = self.estimates, self.psi
        for j in range(self.positional):
            est[j] += g * psi[j]
        if self.gain_at >= 0:
            est[self.gain_at] += self.input_gain * vw * psi[self.gain_at]

    def torque(self, y: float) -> float:
        """``sum thj psi_j(y)``: the estimated position torque at ``y``, per unit inertia (the
        regressors held for the observer stay)."""
        at = self.at
        self._fill(at, y)
        return self._dot(at, self.positional)

    def command(self, u: float) -> float:
        """The input that makes ``u`` on an axis whose torque constant is off by the estimate
        (``u / (1 + d)``, the gain kept above a fifth)."""
        if self.gain_at < 0:
            return u
        return u / max(0.2, 1.0 + self.estimates[self.gain_at])

    def largest(self) -> float:
        """The largest estimate in magnitude (NaN where one is not a number)."""
        top = 0.0
        for value in self.estimates:
            if value != value:
                return value
            top = max(top, abs(value))
        return top
