"""Continuous-time closed loop, solved by a stiff ODE solver: the reference for the sampled loop.

Plant, observer (in estimate coordinates) and tracking law are all continuous; the
position is exact (no encoder).  Needs scipy (the ``test`` extra).
"""

from __future__ import annotations

import numpy as np

from drive.core.hydraulic_observer import HydraulicObserver
from drive.core.laws import HydraulicLaw, MechanicalLaw
from drive.core.observer import observer_derivative, paper_initial_state
from drive.core.reference import make_reference
from drive.errors import UsageError
from emulator.offline.simulate import Scenario, plant_and_controller


def solve_continuous(
    scenario: Scenario, method: str = "LSODA", rtol: float = 1e-9, atol: float = 1e-11
) -> dict[str, np.ndarray]:
    """Solve the continuous loop of ``scenario``; series sampled at the tick times."""
    from scipy.integrate import solve_ivp

    plant, ctrl = plant_and_controller(scenario)
    cfg = scenario.controller
    obs = ctrl.observer
    law = ctrl.law
    ref = make_reference(scenario.reference, **scenario.reference_params)
    hydraulic = isinstance(obs, HydraulicObserver)
    if cfg.initial == "paper":
        est = paper_initial_state(cfg.observer, scenario.x1_0)
    else:
        est = cfg.initial_estimates
    x0 = [*plant.state(), est.x2hat, est.theta1_hat, est.theta2_hat]
    if hydraulic:
        x0.append(0.0)
    n_plant = len(plant.state())
    inertia, limit = cfg.inertia, cfg.torque_limit

    def command(t: float, x: np.ndarray) -> float:
        xh, th1, th2 = x[n_plant : n_plant + 3]
        obs.set_speed(float(xh))
        obs.theta1_hat, obs.theta2_hat = float(th1), float(th2)
        if isinstance(obs, HydraulicObserver):
            obs.x3hat = float(x[-1])
        r, rd, rdd = ref(t)
        assert isinstance(law, (MechanicalLaw, HydraulicLaw))
        torque = inertia * law(obs, float(x[0]), r, rd, rdd)
        return min(limit, max(-limit, torque))

    def rhs(t: float, x: np.ndarray) -> list[float]:
        torque = command(t, x)
        u = torque / inertia
        dplant = plant.derivative(x[:n_plant].tolist(), torque)
        est = (float(x[n_plant]), float(x[n_plant + 1]), float(x[n_plant + 2]))
        if isinstance(obs, HydraulicObserver):
            c = obs.coeffs
            x3h = float(x[-1])
            d = list(observer_derivative(cfg.observer, est, c.a1 * x3h, float(x[1])))
            return [*dplant, *d, -c.a2 * est[0] - c.a3 * x3h + u]
        return [*dplant, *observer_derivative(cfg.observer, est, u, float(x[1]))]

    t_eval = np.arange(scenario.ticks) * cfg.dt
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), x0, method=method, rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success:
        raise UsageError(f"continuous-time solve failed: {sol.message}")
    y = sol.y
    return {
        "t": sol.t,
        "r": np.array([ref(t)[0] for t in sol.t]),
        "x1": y[0],
        "x2": y[1],
        "x2hat": y[n_plant],
        "theta1_hat": y[n_plant + 1],
        "theta2_hat": y[n_plant + 2],
    }
