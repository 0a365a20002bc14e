"""The sampled observer against the paper's claims and against the continuous-time loop."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.observer import (
    ObserverParams,
    ObserverState,
    integral_states,
    log_cosh,
    paper_initial_state,
)
from drive.core.reference import Chirp
from emulator.offline.simulate import Scenario, simulate


def scenario(plant: str, k1: float, duration: float = 150.0) -> Scenario:
    return Scenario(
        plant=plant, duration=duration, controller=ControllerConfig(observer=ObserverParams(k1=k1))
    )


@pytest.mark.parametrize("k1", [3.0, 7.0])
def test_model_matched_estimates_converge_to_true_parameters(k1: float) -> None:
    # Proposition 2: with eq. (1) as the plant, the chirp excites enough for th -> (0.4, 1.0).
    summary = simulate(scenario("coulomb", k1)).summary()
    assert summary["theta1_hat"] == pytest.approx(0.4, rel=0.03)
    assert summary["theta2_hat"] == pytest.approx(1.0, rel=0.03)
    assert summary["rms_velocity_error"] < 5e-3


@pytest.mark.parametrize(("plant", "k1"), [("lugre", 1.0), ("lugre", 3.0), ("lugre", 7.0), ("coulomb", 1.0)])
def test_sampled_loop_lands_on_continuous_time_loop(plant: str, k1: float) -> None:
    pytest.importorskip("scipy")
    from tests.paper_equations import closed_loop

    sc = scenario(plant, k1)
    sampled = simulate(sc).series
    continuous = closed_loop(sc)  # the paper's equations, written out again in the tests
    for key in ("theta1_hat", "theta2_hat"):
        assert sampled[key][-1] == pytest.approx(continuous[key][-1], rel=0.03), key
    # the sampled law tracks as the continuous-time loop does (docs/sampled-law.md); the
    # paper's law, evaluated at the sample, is several times worse at 1 kHz
    rms = rms_tail(sampled)
    reference = rms_tail(continuous)
    assert rms < 1.5 * reference, (rms, reference)
    if plant == "lugre":
        paper = simulate(replace(sc, controller=replace(sc.controller, law="paper"))).series
        assert rms_tail(paper) > 2.5 * reference


def test_the_scripts_continuous_loop_is_the_paper_s() -> None:
    """emulator.offline.continuous (the figures' reference: scripts/reproduce_paper.py) integrates the
    estimates with the production's right-hand sides; the paper's integral states of eq. (5),
    written out again in the tests, give the same loop."""
    pytest.importorskip("scipy")
    from emulator.offline.continuous import solve_continuous
    from tests.paper_equations import closed_loop

    for plant in ("lugre", "coulomb"):
        sc = scenario(plant, 3.0, duration=20.0)
        ours, paper = solve_continuous(sc), closed_loop(sc)
        for key in ("x1", "x2", "x2hat", "theta1_hat", "theta2_hat"):
            scale = float(np.max(np.abs(paper[key])))
            assert float(np.max(np.abs(ours[key] - paper[key]))) < 1e-5 * scale, (plant, key)


def rms_tail(series: dict[str, np.ndarray]) -> float:
    """RMS of r - x1 over the last 20 % of the run."""
    tail = series["t"] >= 0.8 * series["t"][-1]
    e = (series["r"] - series["x1"])[tail]
    return float(np.sqrt(np.mean(e * e)))


def test_forward_euler_of_integral_states_would_not_land() -> None:
    # The trap of the design notes, kept as evidence that the update form matters.
    from scripts.discretization_trap import run_sampled

    sc = scenario("lugre", 1.0)
    good = run_sampled(sc, forward_euler=False)
    bad = run_sampled(sc, forward_euler=True)
    assert good == (simulate(sc).series["theta1_hat"][-1], simulate(sc).series["theta2_hat"][-1])
    assert abs(bad[1] - good[1]) > 1.0  # th2hat lands near 10.8 instead of 1.15


def test_paper_initial_conditions() -> None:
    p = ObserverParams(k1=1.0, vartheta=100.0)
    est = paper_initial_state(p, 0.1)
    assert est.x2hat == pytest.approx(0.1)
    assert est.theta1_hat == pytest.approx(-0.5)
    assert est.theta2_hat == pytest.approx(-(math.log(math.cosh(10.0))))
    assert integral_states(p, est, 0.1) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # the first command of the paper's run is about 70 N m
    ctrl = AdaptiveController(ControllerConfig(observer=p), Chirp())
    assert ctrl.step(0.1) == pytest.approx(70.6, abs=0.1)


def test_starting_from_given_estimates() -> None:
    given = ObserverState(x2hat=0.2, theta1_hat=0.3, theta2_hat=0.9)
    cfg = ControllerConfig(initial="estimates", initial_estimates=given)
    ctrl = AdaptiveController(cfg, Chirp())
    ctrl.step(0.1)
    assert ctrl.observer.state == given
    # and the integral states that reproduce them round-trip
    p = cfg.observer
    x2i, t1i, t2i = integral_states(p, given, 0.1)
    assert x2i + p.k1 * 0.1 == pytest.approx(given.x2hat)
    assert t1i - p.vartheta * given.x2hat**2 / (2 * p.k1) == pytest.approx(given.theta1_hat)
    assert t2i - log_cosh(p.vartheta * given.x2hat) / p.k1 == pytest.approx(given.theta2_hat)


def test_log_cosh_is_stable_for_large_arguments() -> None:
    xs = np.array([-800.0, -30.0, -1.0, 0.0, 0.5, 30.0, 800.0])
    values = [log_cosh(float(x)) for x in xs]
    assert values[2:5] == pytest.approx(np.log(np.cosh(xs[2:5])).tolist())
    assert values[0] == pytest.approx(800.0 - math.log(2.0))
    assert all(math.isfinite(v) for v in values)


def test_invalid_gains_are_refused() -> None:
    with pytest.raises(ValueError, match="k1"):
        ObserverParams(k1=0.0)
    with pytest.raises(ValueError, match="vartheta"):
        ObserverParams(vartheta=-1.0)


def test_the_count_cell_feeds_the_prediction_within_its_inner_half_and_the_edge_beyond() -> None:
    from drive.core.encoder import CountCell

    cell = CountCell(1.0)  # a count of 1 rad: its inner half is within 0.25 of the centre
    cell.start(0.0)
    assert cell.increment(0.0, 0.2) == pytest.approx(0.2)  # the prediction, inside
    assert cell.increment(0.0, 0.2) == pytest.approx(0.05)  # 0.4 predicted: held at the edge 0.25
    assert cell.increment(1.0, 0.0) == pytest.approx(0.5)  # the next count: its lower edge 0.75
    assert cell.increment(1.0, -2.0) == 0.0  # far below the cell: held at its lower edge again
    assert cell.increment(3.0, 0.0) == pytest.approx(2.0)  # counts skipped: to the new cell's edge
    assert cell.position == pytest.approx(2.75)


def test_faster_rates_track_no_worse_on_a_coarse_encoder() -> None:
    """The speed issue's case on the plant the observer models exactly (Coulomb, k1 = 7,
    14 bits, 150 s): fed count centres, 4 kHz tracks 2.7x worse than 1 kHz (the steps of
    the quantisation error, in step with the speed estimate, bias the friction estimates);
    held in the count's cell, 4 kHz is no worse (docs/sampled-law.md)."""
    from drive.core.encoder import quantum

    def rms(rate: float, cell: bool) -> float:
        config = ControllerConfig(
            dt=1.0 / rate, observer=ObserverParams(k1=7.0), position_quantum=quantum(14) if cell else None
        )
        sc = Scenario(plant="coulomb", duration=150.0, controller=config, encoder_bits=14)
        return float(simulate(sc).summary()["rms_tracking_error"])

    centres = rms(1000.0, False), rms(4000.0, False)
    cell = rms(1000.0, True), rms(4000.0, True)
    assert centres[1] > 2.0 * centres[0]  # the problem
    assert cell[1] <= 1.05 * cell[0]  # fixed
    assert cell[0] < centres[0]  # and no worse at 1 kHz


def test_the_settings_hold_the_observer_in_the_count_cell_of_their_encoder() -> None:
    from drive.core.encoder import quantum
    from drive.settings.controller import load_settings

    assert load_settings(None, {"encoder_bits": 14}).controller_config().position_quantum == quantum(14)
    off = load_settings(None, {"controller": {"count_cell": False}})
    assert off.controller_config().position_quantum is None
