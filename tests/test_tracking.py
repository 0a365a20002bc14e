"""Tracking law, saturation and the paper's k1 trend."""

from __future__ import annotations

import numpy as np
import pytest

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.laws import TrackingGains
from drive.core.observer import FrictionObserver, ObserverParams, paper_initial_state
from drive.core.reference import Chirp, Constant
from drive.errors import SafetyFault
from emulator.offline.simulate import Scenario


def test_paper_gains_give_poles_near_minus_1_and_minus_99() -> None:
    p1, p2 = TrackingGains(100.0, 100.0).poles()
    assert sorted([p1.real, p2.real]) == pytest.approx([-98.9898, -1.0102], abs=1e-4)


def test_gains_from_poles_round_trip() -> None:
    gains = TrackingGains.from_poles(-10.0, -98.0)
    assert (gains.alpha1, gains.alpha2) == (980.0, 108.0)
    assert sorted(p.real for p in gains.poles()) == pytest.approx([-98.0, -10.0])
    with pytest.raises(ValueError, match="negative real parts"):
        TrackingGains.from_poles(1.0, -2.0)


def test_saturated_command_is_what_the_observer_is_fed() -> None:
    params = ObserverParams(k1=1.0)
    cfg = ControllerConfig(observer=params, torque_limit=5.0)
    ctrl = AdaptiveController(cfg, Chirp())
    assert ctrl.step(0.1) == 5.0  # the paper's first command, about 70, is clipped
    assert ctrl.saturated
    twin = FrictionObserver(params, paper_initial_state(params, 0.1))
    twin.update(0.1001 - 0.1, 5.0 / cfg.inertia, cfg.dt)
    ctrl.step(0.1001)
    assert ctrl.observer.state == twin.state


def test_reported_applied_torque_overrides_the_command() -> None:
    params = ObserverParams(k1=1.0)
    cfg = ControllerConfig(observer=params, inertia=2.0)
    ctrl = AdaptiveController(cfg, Constant(0.0))
    ctrl.step(0.0)
    twin = FrictionObserver(params, paper_initial_state(params, 0.0))
    twin.update(0.0, 3.0 / 2.0, cfg.dt)
    ctrl.step(0.0, applied_torque=3.0)
    assert ctrl.observer.state == twin.state


def test_non_finite_position_is_a_safety_fault() -> None:
    ctrl = AdaptiveController(ControllerConfig(), Chirp())
    ctrl.step(0.0)
    with pytest.raises(SafetyFault, match="not finite"):
        ctrl.step(float("nan"))


def test_continuous_time_tracking_error_falls_as_k1_grows() -> None:
    pytest.importorskip("scipy")
    from tests.paper_equations import closed_loop

    errors = []
    for k1 in (1.0, 3.0, 7.0):
        # 60 s of the chirp: the order holds from there on (150 s, the paper's, takes 2.5x longer)
        sc = Scenario(
            plant="lugre", duration=60.0, controller=ControllerConfig(observer=ObserverParams(k1=k1))
        )
        s = closed_loop(sc)  # the paper's equations, written out again in the tests
        tail = s["t"] >= 0.8 * sc.duration
        e = (s["r"] - s["x1"])[tail]
        errors.append(float(np.sqrt(np.mean(e * e))))
    assert errors[0] > errors[1] > errors[2]
