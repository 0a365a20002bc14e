"""The paper's equations written out a second time, from the paper and not from the code,
so that a stiff reference solution does not integrate the production's own right-hand
sides: a mis-copied sign in a plant or the observer would sit on both sides of such a
test and cancel.

- Plants: eq. (1) with the inertia ``J`` restored (the paper lumps it into ``u``), the
  LuGre system of the simulation section (Table 1's names) and the hydro-mechanical
  system of Section 4.
- The observer of Proposition 1 (eq. 5) in the paper's own coordinates: the integral
  states ``x2I, th1I, th2I`` and the proportional terms ``k1 x1``,
  ``-vartheta x2hat^2 / (2 k1)``, ``-log cosh(vartheta x2hat) / k1``.  The production
  code integrates the estimates themselves; the two must agree only if both are right.
- The certainty-equivalent law, eq. (22).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def log_cosh(a: float) -> float:
    """``log(cosh(a))`` without overflow."""
    a = abs(a)
    return a + math.log1p(math.exp(-2.0 * a)) - math.log(2.0)


def coulomb(
    j: float, viscous: float, coulomb: float, vartheta: float
) -> Callable[[list[float], float], list[float]]:
    """Eq. (1): ``x1' = x2``, ``J x2' = -viscous x2 - coulomb tanh(vartheta x2) + tau``."""

    def rhs(x: list[float], tau: float) -> list[float]:
        return [x[1], (tau - viscous * x[1] - coulomb * math.tanh(vartheta * x[1])) / j]

    return rhs


def lugre(
    j: float, sigma0: float, sigma1: float, sigma2: float, fc: float, fs: float, vs: float
) -> Callable[[list[float], float], list[float]]:
    """The simulation section's LuGre system: ``J x2' = -sigma2 x2 - sigma1 z' - sigma0 z + tau``,
    ``z' = x2 - sigma0 |x2| z / (Fc + (Fs - Fc) exp(-(x2 / vs)^2))``; state ``(x1, x2, z)``."""

    def rhs(x: list[float], tau: float) -> list[float]:
        x2, z = x[1], x[2]
        dz = x2 - sigma0 * abs(x2) * z / (fc + (fs - fc) * math.exp(-((x2 / vs) ** 2)))
        return [x2, (-sigma2 * x2 - sigma1 * dz - sigma0 * z + tau) / j, dz]

    return rhs


def hydraulic(
    j: float, viscous: float, coulomb: float, vartheta: float, a1: float, a2: float, a3: float
) -> Callable[[list[float], float], list[float]]:
    """Section 4's system, the inertia restored: ``J x2' = -viscous x2 - coulomb tanh(vartheta x2) +
    a1 x3``, ``x3' = -a2 x2 - a3 x3 + u``; state ``(x1, x2, x3)``."""

    def rhs(x: list[float], u: float) -> list[float]:
        x2, x3 = x[1], x[2]
        return [
            x2,
            (-viscous * x2 - coulomb * math.tanh(vartheta * x2) + a1 * x3) / j,
            -a2 * x2 - a3 * x3 + u,
        ]

    return rhs


def plant_rhs(fields: object) -> Callable[[list[float], float], list[float]]:
    """The right-hand side of the plant ``fields`` (a ``PlantFields``) describes, from the
    equations above and what its ``mechanics`` add: the drive's torque scaled by
    ``torque_gain``, less the load, ``gravity sin x`` and ``cogging sin(N x)``, and
    one-sided springs with damping beyond the travel (state in the plant's own frame)."""
    f: object = fields
    j = f.inertia  # type: ignore[attr-defined]
    kind = f.plant  # type: ignore[attr-defined]
    if kind == "coulomb":
        c = f.coulomb  # type: ignore[attr-defined]
        bare = coulomb(j, c.viscous, c.coulomb, c.vartheta)
    elif kind == "lugre":
        g = f.lugre  # type: ignore[attr-defined]
        bare = lugre(j, g.sigma0, g.sigma1, g.sigma2, g.fc, g.fs, g.vs)
    else:
        h = f.hydraulic  # type: ignore[attr-defined]
        a = h.coefficients
        bare = hydraulic(j, h.viscous, h.coulomb, h.vartheta, a.a1, a.a2, a.a3)
    m = f.mechanics  # type: ignore[attr-defined]
    low, high = (-math.inf, math.inf) if m.travel is None else m.travel

    def rhs(x: list[float], tau: float) -> list[float]:
        x1, v = x[0], x[1]
        t = m.torque_gain * tau - m.load_torque - m.gravity_torque * math.sin(x1)
        t -= m.cogging_torque * math.sin(m.cogging_periods * x1)
        if x1 > high:  # pushed back, never pulled in
            t += min(0.0, -m.wall_stiffness * (x1 - high) - m.wall_damping * v)
        elif x1 < low:
            t += max(0.0, -m.wall_stiffness * (x1 - low) - m.wall_damping * v)
        return bare(x, t)

    return rhs


def estimates(k1: float, vartheta: float, x1: float, integral: list[float]) -> tuple[float, float, float]:
    """Eq. (5b, d, f): ``(x2hat, th1hat, th2hat)`` from the integral states and the position."""
    x2i, th1i, th2i = integral
    x2hat = x2i + k1 * x1
    return x2hat, th1i - vartheta * x2hat**2 / (2.0 * k1), th2i - log_cosh(vartheta * x2hat) / k1


def integral_start(
    k1: float, vartheta: float, x1: float, x2hat: float, th1: float, th2: float
) -> list[float]:
    """The integral states at which eq. (5b, d, f) give these estimates at ``x1``."""
    return [x2hat - k1 * x1, th1 + vartheta * x2hat**2 / (2.0 * k1), th2 + log_cosh(vartheta * x2hat) / k1]


def observer(k1: float, vartheta: float, x1: float, integral: list[float], u: float) -> list[float]:
    """Eq. (5a, c, e): the integral states' derivatives; ``u`` the input per unit inertia."""
    x2hat, th1, th2 = estimates(k1, vartheta, x1, integral)
    t = math.tanh(vartheta * x2hat)
    dx2i = -(th1 + k1) * x2hat - th2 * t + u
    return [dx2i, vartheta / k1 * x2hat * (dx2i + k1 * x2hat), vartheta / k1 * t * (dx2i + k1 * x2hat)]


def law(
    alpha1: float,
    alpha2: float,
    vartheta: float,
    x1: float,
    est: tuple[float, float, float],
    ref: tuple[float, float, float],
) -> float:
    """Eq. (22): ``u = th1 x2hat + th2 tanh(v x2hat) + r'' - alpha1 (x1 - r) - alpha2 (x2hat - r')``."""
    x2hat, th1, th2 = est
    r, rd, rdd = ref
    return th1 * x2hat + th2 * math.tanh(vartheta * x2hat) + rdd - alpha1 * (x1 - r) - alpha2 * (x2hat - rd)


def closed_loop(scenario: object) -> dict[str, np.ndarray]:
    """The continuous-time loop of a mechanical ``emulator.offline.simulate.Scenario`` (the plant
    ``coulomb`` or ``lugre``, an ideal axis), solved by LSODA at tight tolerance: eq. (5)
    and eq. (22) on the plant's equations above, the exact position, the torque clipped at
    the limit.  Series at the controller's sample times, as ``solve_continuous`` gives."""
    from scipy.integrate import solve_ivp

    from drive.core.reference import make_reference

    sc: object = scenario
    cfg = sc.controller  # type: ignore[attr-defined]
    model = sc.model  # type: ignore[attr-defined]
    assert model.mechanics.ideal, "the reference plays the paper's plants alone"
    j, limit, j_law = model.inertia, cfg.torque_limit, cfg.inertia  # the plant's, and the law's
    k1, vartheta = cfg.observer.k1, cfg.observer.vartheta
    a1, a2 = cfg.gains.alpha1, cfg.gains.alpha2
    if sc.plant == "coulomb":  # type: ignore[attr-defined]
        c = model.coulomb
        plant, start = coulomb(j, c.viscous, c.coulomb, c.vartheta), [sc.x1_0, sc.x2_0]  # type: ignore[attr-defined]
    elif sc.plant == "lugre":  # type: ignore[attr-defined]
        f = model.lugre
        plant = lugre(j, f.sigma0, f.sigma1, f.sigma2, f.fc, f.fs, f.vs)
        start = [sc.x1_0, sc.x2_0, 0.0]  # type: ignore[attr-defined]
    else:
        raise ValueError(f"no reference for the {sc.plant} plant")  # type: ignore[attr-defined]
    ref = make_reference(sc.reference, **sc.reference_params)  # type: ignore[attr-defined]
    x1_0 = start[0]
    if cfg.initial == "paper":
        integral = [0.0, 0.0, 0.0]
    else:
        e = cfg.initial_estimates
        integral = integral_start(k1, vartheta, x1_0, e.x2hat, e.theta1_hat, e.theta2_hat)
    n = len(start)

    def torque(t: float, x: np.ndarray) -> float:
        est = estimates(k1, vartheta, float(x[0]), x[n:].tolist())
        return min(limit, max(-limit, j_law * law(a1, a2, vartheta, float(x[0]), est, ref(t))))

    def rhs(t: float, x: np.ndarray) -> list[float]:
        tau = torque(t, x)
        return [
            *plant(x[:n].tolist(), tau),
            *observer(k1, vartheta, float(x[0]), x[n:].tolist(), tau / j_law),
        ]

    t_eval = np.arange(sc.ticks) * cfg.dt  # type: ignore[attr-defined]
    sol = solve_ivp(
        rhs,
        (0.0, float(t_eval[-1])),
        [*start, *integral],
        method="LSODA",
        rtol=1e-9,
        atol=1e-11,
        t_eval=t_eval,
    )
    assert sol.success, sol.message
    est = np.array([estimates(k1, vartheta, x[0], list(x[n:])) for x in sol.y.T])
    return {
        "t": sol.t,
        "r": np.array([ref(t)[0] for t in sol.t]),
        "x1": sol.y[0],
        "x2": sol.y[1],
        "x2hat": est[:, 0],
        "theta1_hat": est[:, 1],
        "theta2_hat": est[:, 2],
    }
