"""Excitation monitor against a direct computation of the windowed matrix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drive.core.excitation import ExcitationMonitor


def test_level_is_smallest_eigenvalue_of_windowed_integral() -> None:
    dt, window, v = 1e-3, 0.5, 100.0
    mon = ExcitationMonitor(window, dt, v)
    xs = [0.3 * math.sin(2 * math.pi * 1.3 * k * dt) + 0.05 for k in range(3000)]
    for x in xs:
        mon.update(x)
    last = np.array(xs[-round(window / dt) :])
    phi = np.stack([last, np.tanh(v * last)])
    expected = np.linalg.eigvalsh(phi @ phi.T * dt)[0]
    assert mon.level == pytest.approx(expected, rel=1e-9)
    assert mon.level > 1e-3


def test_window_forgets_old_excitation() -> None:
    mon = ExcitationMonitor(0.5, 1e-3, 100.0)
    for k in range(1000):
        mon.update(0.3 * math.sin(0.02 * k))
    assert mon.level > 0.0
    for _ in range(510):
        mon.update(0.0)
    assert mon.level == 0.0


def test_constant_speed_is_not_exciting() -> None:
    mon = ExcitationMonitor(1.0, 1e-3, 100.0)
    for _ in range(2000):
        mon.update(0.2)
    assert mon.level == pytest.approx(0.0, abs=1e-9)


def test_the_series_at_once_is_the_monitor_after_each_sample() -> None:
    # simulate and the tuning pass record the level after the run, from the speed series
    from drive.core.excitation import level_series

    dt, window, v = 1e-3, 0.5, 100.0
    xs = np.array([0.3 * math.sin(2 * math.pi * 1.3 * k * dt) * math.exp(-k * dt) for k in range(3000)])
    mon = ExcitationMonitor(window, dt, v)
    levels = []
    for x in xs:
        mon.update(float(x))
        levels.append(mon.level)
    np.testing.assert_allclose(level_series(xs, window, dt, v), levels, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("hydraulic", [False, True], ids=["friction", "hydraulic"])
def test_the_observer_keeps_its_regressor_with_its_speed(hydraulic: bool) -> None:
    # the law, the acceleration and the monitor read tanh(v x2hat) from the observer: it must
    # follow every way the speed is set
    from drive.core.hydraulic_observer import HydraulicCoefficients, HydraulicObserver
    from drive.core.observer import FrictionObserver, ObserverParams, ObserverState

    params, start = ObserverParams(k1=300.0, vartheta=80.0), ObserverState(0.01, 0.2, 0.5)
    obs = (
        HydraulicObserver(params, HydraulicCoefficients(), 1.5, start)
        if hydraulic
        else FrictionObserver(params, start)
    )
    assert obs.tanh_x2hat == math.tanh(80.0 * 0.01)
    for k in range(50):
        obs.update(1e-3 * math.sin(0.1 * k), 0.3, 1e-3)
        assert obs.tanh_x2hat == math.tanh(80.0 * obs.x2hat)
    obs.set_speed(-0.02)
    assert (obs.x2hat, obs.tanh_x2hat) == (-0.02, math.tanh(80.0 * -0.02))
    obs.reset(ObserverState(0.004, 0.0, 0.0))
    assert obs.tanh_x2hat == math.tanh(80.0 * 0.004)
