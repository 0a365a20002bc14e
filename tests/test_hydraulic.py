"""Proposition 3: the observer of the hydro-mechanical system and its k1_min."""

from __future__ import annotations

import pytest

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.hydraulic_observer import HydraulicCoefficients, HydraulicObserver, k1_min
from drive.core.observer import ObserverParams
from drive.core.reference import Sine
from emulator.plants import HydraulicPlant


def test_observer_converges_on_the_hydraulic_plant() -> None:
    coeffs = HydraulicCoefficients()
    cfg = ControllerConfig(observer=ObserverParams(k1=3.0), hydraulic=coeffs)
    ctrl = AdaptiveController(cfg, Sine())
    plant = HydraulicPlant()
    plant.reset(0.1, 0.5)
    obs = ctrl.observer
    assert isinstance(obs, HydraulicObserver)
    worst_speed = worst_pressure = 0.0
    for k in range(60_000):
        u = ctrl.step(plant.position)
        if k >= 50_000:
            worst_speed = max(worst_speed, abs(obs.x2hat - plant.velocity))
            worst_pressure = max(worst_pressure, abs(obs.x3hat - plant.pressure))
        plant.step(u, cfg.dt)
    assert worst_speed < 0.02  # the speed amplitude of the sine is pi rad/s
    assert worst_pressure < 0.02
    assert obs.theta1_hat == pytest.approx(0.4, rel=0.05)
    assert obs.theta2_hat == pytest.approx(1.0, rel=0.05)


def test_k1_below_k1_min_is_refused() -> None:
    coeffs = HydraulicCoefficients()
    minimum = k1_min(coeffs, theta2_bound=3.0, vartheta=100.0)
    assert minimum == pytest.approx((100.0**2 * 3.0 * 0.5 + 0.5 * (1.0 / 10.0) ** 2) / 100.0)
    with pytest.raises(ValueError, match=r"k1 = 1 is below k1_min = 150"):
        HydraulicObserver(ObserverParams(k1=1.0), coeffs, theta2_bound=3.0)
    HydraulicObserver(ObserverParams(k1=minimum), coeffs, theta2_bound=3.0)


def test_small_theta2_bound_needs_only_the_pressure_coupling_term() -> None:
    coeffs = HydraulicCoefficients(a1=2.0, a2=4.0, a3=1.0)
    assert k1_min(coeffs, 1.5, 100.0) == pytest.approx(0.5 * 4.0 / 100.0)
