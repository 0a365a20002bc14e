"""The inertia and the friction of an axis, from the positions it reported and the torque
the drive held between them: no speed measured, no acceleration differentiated twice.

The model is ``J x'' = u - b x' - Fc sign(x') - L`` (inertia, viscous, Coulomb, a constant
load).  Integrated over a window ``[k1, k2]`` it is linear in the unknowns::

    int u = J (v(k2) - v(k1)) + b (x(k2) - x(k1)) + Fc int sign(v) + L (t2 - t1)

and every term is averaged over the box of times ``[k - s, k + s]`` around each end, so
the speed at an end is the positions' exact central difference over the box (``v =
(x(k+s) - x(k-s)) / (2 s h)``) and no term lags another.  Windows where the axis is (nearly) at rest are left
out: there the sign of the speed, and the static friction, are unknown.  A least-squares
fit gives the figures, their standard errors and the conditioning of the regressors; what
the data cannot tell apart is refused (:class:`NotIdentifiable`), never guessed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drive.errors import DriveError

Array = npt.NDArray[np.float64]

MAX_CONDITION = 1e4  # of the scaled regressors; beyond it two of them are one
MAX_INERTIA_ERROR = 0.02  # the inertia's relative standard error, at most
MAX_FRICTION_CORRELATION = 0.995  # viscous against Coulomb, beyond it they are one


class NotIdentifiable(DriveError):
    """The data cannot tell the figures apart; the message says which and why."""


@dataclass(frozen=True)
class Identified:
    """The figures and how far to trust them.

    Attributes:
        inertia: ``J``, kg m^2 (the plant's unit of inertia).
        viscous: ``b``, N m s/rad.
        coulomb: ``Fc``, N m.
        load: ``L``, N m, against positive torque.
        inertia_error: The inertia's relative standard error.
        residual: RMS of the fit's residual over RMS of the torque integrals (0: exact).
        condition: Condition number of the scaled regressors.
        windows: How many windows the fit used.
        peak_speed: The largest speed the excitation reached, rad/s.
        terms: The position terms' torques asked for (``psi``'s columns), N m.
        terms_error: Their standard errors, N m.
        box: The box's half-width kept, samples (of :data:`BOXES`).
    """

    inertia: float
    viscous: float
    coulomb: float
    load: float
    inertia_error: float
    residual: float
    condition: float
    windows: int
    peak_speed: float
    terms: tuple[float, ...] = ()
    terms_error: tuple[float, ...] = ()
    box: int = 0  # the half-width of the box fitted, samples
    terms_load_correlation: tuple[float, ...] = ()  # of each term's figure with the load's


BOXES = (2, 3, 5, 8, 12, 20, 30)  # half-widths tried; the window spans four of them


@dataclass(frozen=True)
class _Fit:
    estimate: Array  # J, b, Fc, L, then the position terms'
    error: Array  # their standard errors
    condition: float
    residual: float
    correlation: float  # of viscous and Coulomb
    windows: int
    box: int
    load_correlation: Array  # of each figure with the load's


def identify(
    positions: Array,
    torques: Array,
    dt: float,
    count: float,
    psi: Callable[[Array], Array] | None = None,
    boxes: tuple[int, ...] = BOXES,
) -> Identified:
    """Fit the model to ``positions[k]`` (NaN: no position at sample ``k``) and
    ``torques[k]``, the torque held from sample ``k`` to ``k + 1``; ``count``: the
    encoder's count, rad; ``psi``: torques of the position to fit too (gravity's sin and
    cos, cogging's harmonics), a function of the positions giving a column each;
    ``boxes``: the boxes tried (one: fits told apart by their residuals, on the same windows).

    The box is chosen from the data: each of :data:`BOXES` is fitted, and the one whose
    inertia comes with the smallest relative standard error is kept.  The speed's error
    from the encoder's counts is known (a count's rounding, uniform) and is taken out of
    the fit, so a slow axis's inertia is not biased low.
    """
    x = np.asarray(positions, dtype=float)
    u = np.asarray(torques, dtype=float)
    n = len(x)
    if n != len(u) or n < 200:
        raise NotIdentifiable(f"{n} samples: too few to identify from (at least 200)")
    columns = None if psi is None else psi(_filled(x))
    fits = [f for f in (_fit(x, u, dt, count, box, columns) for box in boxes) if f is not None]
    if not fits:
        raise NotIdentifiable(
            "the axis never moved one way long enough (30 windows of at least 8 samples): "
            "give the excitation more room or torque"
        )
    best = min(fits, key=lambda f: f.error[0] / abs(f.estimate[0]) if f.estimate[0] != 0 else math.inf)
    j, b, fc, load = (float(e) for e in best.estimate[:4])
    if best.condition > MAX_CONDITION:
        raise NotIdentifiable(
            f"the regressors are conditioned {best.condition:.3g} (at most {MAX_CONDITION:g}): inertia, "
            "friction and load cannot be told apart from this excitation"
        )
    if not j > 0.0 or best.error[0] / j > MAX_INERTIA_ERROR:
        raise NotIdentifiable(
            f"the inertia is {j:.4g} +- {best.error[0]:.2g} kg m^2 (a relative error above "
            f"{MAX_INERTIA_ERROR:.0%}): the excitation says too little of it"
        )
    if abs(best.correlation) > MAX_FRICTION_CORRELATION:
        raise NotIdentifiable(
            f"viscous and Coulomb friction correlate {best.correlation:+.3f} in the fit: the "
            "excitation's speeds do not tell them apart"
        )
    speeds = np.abs(np.diff(x)) / dt
    return Identified(
        inertia=j,
        viscous=b,
        coulomb=fc,
        load=load,
        inertia_error=float(best.error[0] / j),
        residual=best.residual,
        condition=best.condition,
        windows=best.windows,
        peak_speed=float(np.nanmax(speeds)),
        terms=tuple(float(e) for e in best.estimate[4:]),
        terms_error=tuple(float(e) for e in best.error[4:]),
        box=best.box,
        terms_load_correlation=tuple(float(c) for c in best.load_correlation[4:]),
    )


def _filled(x: Array) -> Array:
    """``x`` with its gaps (NaN) filled in by straight lines, for the position's torques."""
    known = ~np.isnan(x)
    k = np.arange(len(x))
    return np.interp(k, k[known], x[known])


def _fit(x: Array, u: Array, h: float, count: float, s: int, psi: Array | None = None) -> _Fit | None:
    """The least-squares fit with a box of ``2 s`` samples, windows of ``4 s``; None where
    fewer than 30 windows saw the axis move one way throughout.  ``psi``: the position
    torques' columns at each sample, integrated over each window as the torque is."""
    n = len(x)
    width = 4 * s
    v = np.full(n, np.nan)  # the box's speed at every sample (NaN near gaps and the ends)
    v[s:-s] = (x[2 * s :] - x[: -2 * s]) / (2 * s * h)
    # the sign of the speed is trusted where the box's speed clears a few counts, 2 % of
    # the fastest (where friction turns smoothly) and how much it changes across the box
    # (so the speed itself keeps its sign throughout)
    change = np.full(n, np.inf)
    change[s:-s] = np.abs(v[2 * s :] - v[: -2 * s])
    rest = 3.0 * count / (2 * s * h) + 0.02 * np.nanmax(np.abs(v)) + change
    way = np.where(np.abs(v) > rest, np.sign(np.nan_to_num(v)), 0.0)
    cu = np.concatenate(([0.0], np.cumsum(u * h)))  # cu[k]: the integral of u up to sample k
    t = np.arange(n + 1) * h
    # each integral averaged over the box [k - s, k + s] of times: the integrals are
    # piecewise linear between samples, so the trapezoid's weights make it exact
    kernel = np.ones(2 * s + 1)
    kernel[0] = kernel[-1] = 0.5
    kernel /= 2 * s
    avg_u = np.convolve(cu, kernel, mode="valid")  # avg_u[k - s]: the box around sample k
    avg_t = np.convolve(t, kernel, mode="valid")
    avg_x = np.convolve(x, kernel, mode="valid")  # the position's integral's box, to O(h^2)
    k1 = np.arange(2 * s, n - width - 2 * s, s)
    k2 = k1 + width
    # a window counts where the axis moved one way from its first box to its last
    runs = np.convolve(way, np.ones(width + 2 * s + 1), mode="valid")  # runs[k1 - s]: sum over the box
    keep = np.abs(runs[k1 - s]) == width + 2 * s + 1
    k1, k2 = k1[keep], k2[keep]
    if len(k1) < 30:
        return None
    i1, i2 = k1 - s, k2 - s
    direction = way[k1]
    a = np.column_stack(
        (v[k2] - v[k1], avg_x[i2] - avg_x[i1], direction * (t[k2] - t[k1]), avg_t[i2] - avg_t[i1])
    )
    if psi is not None:  # continuous in time, unlike the torque held: by trapezoids
        ends = np.vstack((psi, psi[-1:]))
        cpsi = np.vstack((np.zeros(psi.shape[1]), np.cumsum(0.5 * (ends[:-1] + ends[1:]) * h, axis=0)))
        avg = np.column_stack([np.convolve(c, kernel, mode="valid") for c in cpsi.T])
        a = np.column_stack((a, avg[i2] - avg[i1]))
    y = avg_u[i2] - avg_u[i1]
    scale = np.sqrt(np.mean(a * a, axis=0))
    # one way only: Coulomb and load are one; no torque over any window: nothing to fit
    if np.any(scale == 0.0) or not float(y @ y) > 0.0:
        return None
    an = a / scale
    gram = an.T @ an
    # the speeds' error from the counts' rounding (uniform, q^2/12 a position), out of the fit
    noise = 4.0 * (count * count / 12.0) / (2 * s * h) ** 2 / scale[0] ** 2
    gram[0, 0] -= len(y) * noise
    if np.linalg.eigvalsh(gram)[0] <= 0.0:  # the counts' noise is all there is of the speeds
        return None
    try:
        coef = np.linalg.solve(gram, an.T @ y)
        inverse = np.linalg.inv(gram)
    except np.linalg.LinAlgError:  # two regressors are one over these windows: no fit with this box
        return None
    residual = y - an @ coef
    sigma2 = float(residual @ residual) / max(1, len(y) - a.shape[1])
    cov = sigma2 * inverse
    spread = math.sqrt(max(0.0, float(cov[1, 1] * cov[2, 2])))
    if not spread > 0.0:  # an exact fit (no noise left): the correlation is not defined
        return None
    return _Fit(
        estimate=coef / scale,
        error=np.sqrt(np.abs(np.diag(cov))) / scale,
        condition=float(np.linalg.cond(an)),
        residual=float(math.sqrt(float(residual @ residual) / float(y @ y))),
        correlation=float(cov[1, 2] / spread),
        windows=len(y),
        box=s,
        load_correlation=cov[3] / np.sqrt(np.abs(np.diag(cov)) * abs(cov[3, 3])),
    )
