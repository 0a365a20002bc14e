"""Plants against tight-tolerance stiff reference solutions of the same zero-order hold, the
equations of the references written out again in tests/paper_equations.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.plants import CoulombPlant, HydraulicPlant, LuGrePlant, Plant, make_plant
from emulator.plants.expint import pair_step, phi1, phi2, scalar_step
from tests.paper_equations import plant_rhs


def torque_profile(t: float) -> float:
    # amplitude 2 > Fs = 1.5: breakaway, sliding, reversal and sticking every period
    return 2.0 * math.sin(2.0 * math.pi * 0.5 * t)


def reference_response(name: str, start: tuple[float, ...], duration: float, dt: float) -> np.ndarray:
    """The paper's plant ``name`` with its default parameters, from the equations written out
    again in the tests (tests/paper_equations.py), each held sample solved tightly."""
    from scipy.integrate import solve_ivp

    from drive.settings.plant import PlantFields

    rhs = plant_rhs(PlantFields(plant=name))  # type: ignore[arg-type]
    x = np.array(start, dtype=float)
    out = [x.copy()]
    for k in range(round(duration / dt)):
        tau = torque_profile(k * dt)
        sol = solve_ivp(
            lambda _t, s, tau=tau: rhs(list(s), tau),
            (0.0, dt),
            x,
            method="Radau",
            rtol=1e-10,
            atol=1e-12,
        )
        x = sol.y[:, -1]
        out.append(x.copy())
    return np.array(out)


def stepped_response(plant: Plant, duration: float, dt: float) -> np.ndarray:
    out = [plant.state()]
    for k in range(round(duration / dt)):
        plant.step(torque_profile(k * dt), dt)
        out.append(plant.state())
    return np.array(out)


@pytest.mark.parametrize("name", ["lugre", "coulomb", "hydraulic"])
def test_open_loop_response_matches_stiff_reference(name: str) -> None:
    pytest.importorskip("scipy")
    duration, dt = 4.0, 1e-3
    plant = make_plant(name)
    ref = reference_response(name, plant.state(), duration, dt)
    got = stepped_response(plant, duration, dt)
    for i, label in ((0, "position"), (1, "velocity")):
        amplitude = np.max(np.abs(ref[:, i]))
        assert amplitude > 0.05, label  # the profile really moves the plant
        assert np.max(np.abs(got[:, i] - ref[:, i])) < 0.005 * amplitude, label


def test_lugre_sticks_below_coulomb_level_and_slides_above() -> None:
    plant = LuGrePlant()
    for _ in range(500):
        plant.step(0.9, 1e-3)  # below Fc: the bristles hold it (pre-sliding only)
    assert abs(plant.velocity) < 1e-9
    assert plant.position == pytest.approx(0.9 / 1e5 * 4, rel=0.2)  # about 4 z: mostly spring
    assert plant.bristle == pytest.approx(0.9 / 1e5, rel=1e-6)
    for _ in range(500):
        plant.step(2.0, 1e-3)
    assert plant.velocity > 0.2
    # in steady sliding the friction approaches Fc + sigma2 v
    assert plant.friction() == pytest.approx(1.0 + 0.4 * plant.velocity, rel=0.02)


def test_coulomb_reset_and_state() -> None:
    plant = CoulombPlant()
    plant.reset(position=0.1, velocity=0.5)
    assert (plant.position, plant.velocity) == (0.1, 0.5)
    plant.set_state([1.0, -2.0])
    assert plant.state() == (1.0, -2.0)


def test_hydraulic_pressure_state() -> None:
    plant = HydraulicPlant()
    plant.reset()
    for _ in range(2000):
        plant.step(1.0, 1e-3)
    assert plant.pressure > 0.0
    assert plant.velocity > 0.0


def test_phi_functions_match_their_definitions() -> None:
    for z in (-50.0, -1.0, -1e-2, -1e-3, -1e-4, 0.0, 1e-4, 0.3):
        if abs(z) < 1.0:  # the defining series, summed far past double precision
            exact1 = math.fsum(z**n / math.factorial(n + 1) for n in range(30))
            exact2 = math.fsum(z**n / math.factorial(n + 2) for n in range(30))
        else:
            exact1, exact2 = math.expm1(z) / z, (math.expm1(z) - z) / z**2
        assert phi1(z) == pytest.approx(exact1, rel=1e-12)
        assert phi2(z) == pytest.approx(exact2, rel=1e-9)


@pytest.mark.parametrize(
    "a",
    [
        (-3.0, 1.0, -2.0, -1.0),
        (-1e5, 3e7, 1.0, -1e5),
        (-2.0, 0.0, 0.0, -2.0),
        (0.0, 1.0, -1e4, -316.0),
    ],
)
def test_pair_step_is_exact_for_linear_systems(a: tuple[float, float, float, float]) -> None:
    from scipy.linalg import expm

    a11, a12, a21, a22 = a
    f = np.array([0.7, -0.2])
    h = 1e-3
    aug = np.zeros((4, 4))
    aug[:2, :2] = np.array([[a11, a12], [a21, a22]]) * h
    aug[:2, 2] = f * h
    aug[2, 3] = h
    e = expm(aug)  # [[e^Ah, h phi1 f, h^2 phi2 f], ...] block structure
    d1, d2, i1 = pair_step(a11, a12, a21, a22, float(f[0]), float(f[1]), h)
    assert d1 == pytest.approx(e[0, 2], rel=1e-8, abs=1e-15)
    assert d2 == pytest.approx(e[1, 2], rel=1e-8, abs=1e-15)
    assert i1 == pytest.approx(e[0, 3], rel=1e-7, abs=1e-15)
    dv, iv = scalar_step(a11, 0.7, h)
    assert dv == pytest.approx(0.7 * h * phi1(a11 * h))
    assert iv == pytest.approx(0.7 * h * h * phi2(a11 * h))


def test_unknown_plant_names_the_choices() -> None:
    with pytest.raises(ValueError, match=r"unknown plant .dahl..*lugre"):
        make_plant("dahl")
