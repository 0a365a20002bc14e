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
