"""Which of the torques of the position (gravity, cogging) an axis has, from the same record
as its inertia and friction (:func:`drive.core.identify.identify`), and how large.

Each is a pair of regressors, ``sin x, cos x`` for gravity ``m g l sin(x - x0)`` and ``sin
N x, cos N x`` for cogging at ``N`` periods a turn, integrated over the fit's windows as the
torque is.  A term is kept where its amplitude is :data:`SIGNIFICANT` standard errors from
zero: the paper's plant, which has neither, keeps neither, and a gimbal motor's cogging
stands out by a hundred.  ``N`` is the one given, else the most significant of
:data:`PERIODS`.  The figures are refitted with the terms kept, which moves the friction:
an arm's Coulomb friction fitted without its gravity came out negative.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from drive.core.identify import MAX_FRICTION_CORRELATION, Array, Identified, NotIdentifiable, identify

SIGNIFICANT = 5.0  # standard errors: a term's amplitude beyond it is the axis's
SEARCHED = 10.0  # the same of cogging's amplitude, its N the best of some sixty tried
PERIODS = range(3, 65)  # cogging periods a turn searched (1 and 2 are gravity's shapes)
TRAVELLED = 2.0  # periods the record's travel spans, at least, for N to be searched
SINE_ONLY = 1  # gravity's columns where its cosine is the load's


@dataclass(frozen=True)
class FoundTerms:
    """Attributes:
    fit: The inertia, friction and load, fitted with the terms kept.
    gravity: ``(a, b)`` of ``a sin x + b cos x``, N m; None: not found.
    cogging_periods: ``N``; 0: no cogging found.
    cogging: ``(a, b)`` of ``a sin N x + b cos N x``, N m.
    significance: Each term tried, its amplitude in standard errors.
    """

    fit: Identified
    gravity: tuple[float, float] | None
    cogging_periods: int
    cogging: tuple[float, float]
    significance: dict[str, float]

    @property
    def gravity_torque(self) -> float:
        """``m g l``, N m (0 where none was found)."""
        return 0.0 if self.gravity is None else math.hypot(*self.gravity)

    @property
    def cogging_torque(self) -> float:
        return math.hypot(*self.cogging)


def _columns(gravity: int, periods: int) -> Callable[[Array], Array] | None:
    """The regressors: gravity's ``gravity`` columns (sin, cos), cogging's two at ``periods``."""
    if not gravity and not periods:
        return None

    def psi(x: Array) -> Array:
        cols = [np.sin(x), np.cos(x)][:gravity]
        if periods:
            cols += [np.sin(periods * x), np.cos(periods * x)]
        return np.column_stack(cols)

    return psi


def _significance(fit: Identified, first: int) -> float:
    """The amplitude of the pair of terms from ``first`` on, in its standard errors."""
    a, b = fit.terms[first], fit.terms[first + 1]
    amplitude = math.hypot(a, b)
    if amplitude == 0.0:
        return 0.0
    sa, sb = fit.terms_error[first], fit.terms_error[first + 1]
    error = math.hypot(a * sa, b * sb) / amplitude  # of the amplitude, to first order
    return amplitude / error if error > 0.0 else math.inf


def _tried(
    positions: Array, torques: Array, dt: float, count: float, gravity: int, periods: int, box: int
) -> Identified | None:
    try:
        return identify(positions, torques, dt, count, _columns(gravity, periods), (box,))
    except NotIdentifiable:  # these terms cannot be told from the rest: not found
        return None


def _score(fit: Identified, gravity: int, periods: int) -> float:
    """The Bayesian information criterion of a fit on the models' common windows: the residual
    against the parameters it took (two a term)."""
    k = 4 + gravity + 2 * bool(periods)
    return fit.windows * math.log(max(fit.residual, 1e-300) ** 2) + k * math.log(fit.windows)


def _kept(fit: Identified, gravity: int, periods: int, least: float) -> bool:
    """Whether each term of ``fit`` stands :data:`SIGNIFICANT` errors out, and ``least`` N m."""
    if gravity == SINE_ONLY and not abs(fit.terms[0]) >= max(least, SIGNIFICANT * fit.terms_error[0]):
        return False
    if gravity == 2 and not (_significance(fit, 0) >= SIGNIFICANT and math.hypot(*fit.terms[:2]) >= least):
        return False
    i = gravity
    return not periods or (_significance(fit, i) >= SEARCHED and math.hypot(*fit.terms[i : i + 2]) >= least)


def _windows(
    positions: Array, torques: Array, dt: float, count: float, models: list[tuple[int, int]]
) -> tuple[Identified | None, int]:
    """The fit without terms where it can be made, and the box every model is fitted with."""
    try:
        base = identify(positions, torques, dt, count)
        return base, base.box
    except NotIdentifiable as refused:
        for gravity, n in models[-1:] + models:
            try:
                return None, identify(positions, torques, dt, count, _columns(gravity, n)).box
            except NotIdentifiable:
                continue
        raise refused from None


def find_terms(
    positions: Array, torques: Array, dt: float, count: float, periods: int = 0, least: float = 0.0
) -> FoundTerms:
    """The record's figures with the terms it shows; ``periods``: cogging's ``N`` where it
    is known (0: searched); ``least``: N m, an amplitude below it is not kept however
    significant.  Raises :class:`NotIdentifiable` where no model can be fitted, or where
    only one with terms can and none of its terms stands out.

    Every model (none, gravity, cogging at each ``N``, both) is fitted on the same windows,
    and the one of least information criterion whose terms all stand out is kept: over a
    short travel each term alone takes the other's shape (a 6-period cogging fitted as
    gravity of 8 N m against a load of -8), and the residual tells them apart.  The windows
    are those of the fit without terms, or where a light axis's gravity or cogging hides
    its inertia from that fit, those of the first model with terms that fits."""
    travel = float(np.nanmax(positions) - np.nanmin(positions))
    # a period is told from its neighbours only over a few of them: N searched where the
    # travel spans TRAVELLED periods (a given N is fitted however far the axis went)
    candidates = [periods] if periods else [n for n in PERIODS if n * travel >= TRAVELLED * 2 * math.pi]
    models: list[tuple[int, int]] = [(g, n) for n in candidates for g in (0, 2)]
    models.append((2, 0))
    base, box = _windows(positions, torques, dt, count, models)
    best: tuple[float, int, int, Identified | None] = (
        (_score(base, 0, 0), 0, 0, base) if base is not None else (math.inf, 0, 0, None)
    )
    said: dict[str, float] = {}
    for gravity, n in models:
        fit = _tried(positions, torques, dt, count, gravity, n, box)
        if fit is None:
            continue
        if n and not gravity:
            said[f"cogging {n}"] = _significance(fit, 0)
        if gravity and not n:
            said["gravity"] = _significance(fit, 0)
        score = _score(fit, gravity, n)
        if score < best[0] and _kept(fit, gravity, n, least):
            best = (score, gravity, n, fit)
    _, gravity, found_periods, kept = best
    if kept is None:  # only a model with terms fitted, and none of its terms stood out
        identify(positions, torques, dt, count)  # raises, saying why the figures cannot be told
        raise NotIdentifiable("the figures fit only with terms of the position, and none stood out")
    final = kept
    if gravity and abs(final.terms_load_correlation[1]) > MAX_FRICTION_CORRELATION:
        # over a short travel cos x is the load and a curvature, and the fit cannot split
        # them: gravity about the encoder's zero, its sine alone (the run's estimates find
        # the cosine), where that still stands out and the cosine's curvature did not earn
        # its place (else the shape is no gravity's: part of a cogging of few periods)
        sine = _tried(positions, torques, dt, count, SINE_ONLY, found_periods, box)
        full = _score(final, 2, found_periods)
        if (
            sine is not None
            and _kept(sine, SINE_ONLY, found_periods, least)
            and _score(sine, SINE_ONLY, found_periods) <= full
        ):
            final = replace(sine, terms=(sine.terms[0], 0.0, *sine.terms[1:]))
            final = replace(final, terms_error=(sine.terms_error[0], 0.0, *sine.terms_error[1:]))
        else:  # none: the fit without gravity, where there is one (else the whole one stands)
            alone = _tried(positions, torques, dt, count, 0, found_periods, box) if found_periods else base
            if alone is not None:
                gravity, final = 0, alone
    top = sorted((k for k in said if k.startswith("cogging")), key=lambda k: -said[k])[:1]
    significance = {k: said[k] for k in (*top, "gravity") if k in said}
    g = (final.terms[0], final.terms[1]) if gravity else None
    cog = (final.terms[-2], final.terms[-1]) if found_periods else (0.0, 0.0)
    return FoundTerms(final, g, found_periods, cog, significance)
