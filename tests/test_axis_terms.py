"""Gains from the axis and the position terms (issue 39): a bandwidth with the error's
integral, and load, gravity and cogging estimated from the position alone."""

from __future__ import annotations

import math
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum
from drive.core.identify import NotIdentifiable, identify
from drive.core.laws import TrackingGains, axis_bandwidth
from drive.core.observer import ObserverParams
from drive.core.terms import AxisTerms
from drive.errors import ConfigError
from drive.runtime.app import run_controller
from drive.settings.plant import CoulombFriction, LuGreFriction, Mechanics, PlantFields
from drive.tuning.replay import replay
from drive.tuning.traffic import read_log
from drive.tuning.tune import online_settings, replay_setup, tune
from emulator.offline.simulate import Scenario, simulate

DT = 1e-3
Q = quantum(16)
GIMBAL = PlantFields(
    plant="coulomb",
    inertia=5e-5,
    initial_position=0.0,
    initial_velocity=0.0,
    coulomb=CoulombFriction(viscous=2e-5, coulomb=1e-3),
    mechanics=Mechanics(cogging_torque=1.5e-3, cogging_periods=14),
)
ARM = PlantFields(
    plant="lugre",
    inertia=2e-3,
    initial_position=0.0,
    initial_velocity=0.0,
    lugre=LuGreFriction(sigma0=1e3, sigma1=1.0, sigma2=2e-3, fc=0.02, fs=0.03, vs=0.01),
    mechanics=Mechanics(gravity_torque=0.2),
)

SCREW = PlantFields(  # a lead screw whose motor gives 0.85 of the torque asked, under a load
    plant="coulomb",
    inertia=1e-3,
    initial_position=0.0,
    initial_velocity=0.0,
    coulomb=CoulombFriction(viscous=1e-3, coulomb=0.01),
    mechanics=Mechanics(load_torque=0.02, torque_gain=0.85),
)


def sine_on(
    model: PlantFields,
    limit: float,
    terms: AxisTerms | None,
    seconds: float = 10.0,
    sine: tuple[float, float] = (0.4, 1.0),
    **gains: float,
) -> Scenario:
    """The law on ``model`` with the axis's bandwidth (or ``gains``), tracking ``sine``
    (amplitude, rad, and frequency, Hz) from rest at 0."""
    w = axis_bandwidth(DT, Q, model.inertia, limit)
    config = ControllerConfig(
        dt=DT,
        observer=ObserverParams(k1=w),
        gains=TrackingGains(**gains) if gains else TrackingGains.from_bandwidth(w),
        inertia=model.inertia,
        torque_limit=limit,
        initial="estimates",
        position_quantum=Q,
        terms=terms,
    )
    return Scenario(
        plant=model.plant,
        reference="sine",
        reference_params={"amplitude": sine[0], "frequency": sine[1]},
        duration=seconds,
        controller=config,
        encoder_bits=16,
        x1_0=0.0,
        x2_0=0.0,
        model=model,
    )


def offline(model: PlantFields, limit: float, terms: AxisTerms | None, seconds: float = 10.0, **gains: float):
    return simulate(sine_on(model, limit, terms, seconds, **gains))


def test_a_bandwidth_places_three_poles_with_the_integral() -> None:
    gains = TrackingGains.from_bandwidth(300.0)
    assert (gains.alpha2, gains.alpha1, gains.alpha0) == (900.0, 270000.0, 27e6)
    assert all(abs(p + 300.0) < 1.0 for p in gains.poles())  # a triple root: the rounding spreads it
    with pytest.raises(ConfigError, match=r"alpha0 .* must be below alpha1 alpha2"):
        TrackingGains(alpha1=1.0, alpha2=1.0, alpha0=1.0)


def test_the_bandwidth_follows_the_rate_and_the_encoder() -> None:
    """0.3 of the rate where the encoder allows it; lower on a heavy axis with a weak motor,
    whose torque a count of noise would otherwise shake."""
    assert axis_bandwidth(1e-3, Q, 5e-5, 0.2) == pytest.approx(300.0)
    assert axis_bandwidth(1e-4, Q, 5e-5, 0.2) == pytest.approx(math.sqrt(0.02 * 0.2 / (3 * 5e-5 * Q)))
    heavy = axis_bandwidth(1e-3, Q, 1.0, 100.0)
    assert 3.0 * 1.0 * heavy * heavy * Q == pytest.approx(0.02 * 100.0)


def test_the_integral_takes_out_a_constant_load() -> None:
    """A load no term models: without the integral it leaves about T / (J alpha1) of error
    on the same two poles; with it, a few counts."""
    screw = replace(SCREW, mechanics=Mechanics(load_torque=0.05))
    w = axis_bandwidth(DT, Q, 1e-3, 1.0)
    gains = TrackingGains.from_bandwidth(w)
    with_integral = offline(screw, 1.0, None).summary()["rms_tracking_error"]
    two_poles = offline(screw, 1.0, None, alpha1=gains.alpha1, alpha2=gains.alpha2)
    without = two_poles.summary()["rms_tracking_error"]
    assert with_integral < 0.2 * without, (with_integral, without)
    assert with_integral < 3 * Q


def test_cogging_is_estimated_from_the_position_and_cancelled() -> None:
    """Tc sin(14 x), 1.5 mN m on a gimbal motor of 5e-5 kg m^2: the first harmonic's
    estimate lands on it (sine part Tc, cosine part 0) and the error falls below half."""
    plain = offline(GIMBAL, 0.2, None)
    result = offline(GIMBAL, 0.2, AxisTerms(cogging_periods=14))
    # the series hold theta1/theta2 only: the terms' estimates are read off the controller
    # through a run's summary below; here the tracking
    assert result.summary()["rms_tracking_error"] < 0.5 * plain.summary()["rms_tracking_error"]


def run_over_the_bus(
    mechanics: dict[str, float], terms: dict[str, object], log: str | None = None, seconds: float = 8.0
) -> dict[str, object]:
    """The whole flow a user runs: ``drive run`` in lockstep against the emulated gimbal."""
    motor = {
        "plant": "coulomb",
        "inertia": 5e-5,
        "initial_position": 0.0,
        "initial_velocity": 0.0,
        "coulomb": {"viscous": 2e-5, "coulomb": 1e-3},
        "mechanics": mechanics,
    }
    w = axis_bandwidth(DT, Q, 5e-5, 0.2)
    overrides = {
        "duration_s": seconds,
        "reference": {"type": "sine", "params": {"amplitude": 0.4, "frequency": 1.0}},
        "controller": {"inertia": 5e-5, "torque_limit": 0.2, "bandwidth": w, "k1": w, "terms": terms},
        "log": {"file": log},
    }
    bus = {"interface": "emulator", "channel": "default", **motor}
    return run_controller(None, overrides, bus, threading.Event()).as_dict()


def test_the_run_reports_the_cogging_it_found() -> None:
    summary = run_over_the_bus({"cogging_torque": 1.5e-3, "cogging_periods": 14}, {"cogging_periods": 14})
    assert summary["error"] is None, summary["error"]
    terms = summary["terms"]
    assert isinstance(terms, dict)
    assert terms["cogging1_sin"] == pytest.approx(1.5e-3, rel=0.1)  # N m: the axis adds -Tc sin(N x)
    assert abs(terms["cogging1_cos"]) < 0.1 * 1.5e-3


def test_gravity_is_estimated_on_an_arm_with_stiction() -> None:
    """m g l sin(x) = 0.2 N m on a LuGre arm: the estimate of the sine part lands on it."""
    from emulator.offline.simulate import plant_and_controller

    model = ARM
    scenario = sine_on(model, 1.0, AxisTerms(gravity=True), 10.0, (0.8, 0.5))
    plant, ctrl = plant_and_controller(scenario)
    for _ in range(scenario.ticks):
        plant.step(ctrl.step(round(plant.position / Q) * Q), DT)
    assert ctrl.terms is not None
    sin_part, cos_part = (model.inertia * e for e in ctrl.terms.estimates)
    assert sin_part == pytest.approx(0.2, rel=0.1)
    assert abs(cos_part) < 0.02


def test_no_terms_leaves_the_paper_law_bit_for_bit() -> None:
    """Terms all off is the paper's observer and law: the same numbers to the last bit."""
    base = offline(GIMBAL, 0.2, None, seconds=1.0, alpha1=100.0, alpha2=100.0)
    off = offline(GIMBAL, 0.2, AxisTerms(), seconds=1.0, alpha1=100.0, alpha2=100.0)
    for name in ("x2hat", "theta1_hat", "theta2_hat", "torque"):
        assert np.array_equal(base.series[name], off.series[name])


def test_drive_tune_replays_the_terms_to_the_runs_own_estimates(tmp_path: Path) -> None:
    """The log of a run with cogging terms replays, its gain and its terms, to the run's
    own estimates exactly; the candidates are scored with the terms in their model."""
    log = tmp_path / "gimbal.blf"
    summary = run_over_the_bus(
        {"cogging_torque": 1.5e-3, "cogging_periods": 14}, {"cogging_periods": 14}, log=str(log), seconds=2.0
    )
    assert summary["error"] is None, summary["error"]
    report = tune(log, None, None, None, None, progress=False)
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0
    assert online["terms"] == summary["terms"]  # N m, as the run's summary gives them
    settings = online_settings(log, None).settings  # as the run's record holds them
    spec = settings.axis_list()[0]
    setup = replay_setup(settings, spec)
    assert setup.terms is not None
    replayed = replay(read_log(log, settings), setup, spec.controller.k1, spec.controller.vartheta)
    assert replayed.terms is not None
    terms = summary["terms"]
    assert isinstance(terms, dict)
    assert [5e-5 * e for e in replayed.terms[-1]] == [terms["cogging1_sin"], terms["cogging1_cos"]]


def test_terms_started_where_commissioning_measured_them_replay_from_there_exactly(tmp_path: Path) -> None:
    """``terms.initial`` (what ``drive commission`` writes, per unit inertia): the run starts
    from it (three times the cogging, here: the estimate comes back to the axis's), and its
    log replays from the same start to the run's own estimates exactly."""
    log = tmp_path / "started.blf"
    start = 3 * 1.5e-3 / 5e-5
    summary = run_over_the_bus(
        {"cogging_torque": 1.5e-3, "cogging_periods": 14},
        {"cogging_periods": 14, "initial": {"cogging1_sin": start}},
        log=str(log),
        seconds=2.0,
    )
    assert summary["error"] is None, summary["error"]
    terms = summary["terms"]
    assert isinstance(terms, dict)
    assert terms["cogging1_sin"] == pytest.approx(1.5e-3, rel=0.1)
    settings = online_settings(log, None).settings
    setup = replay_setup(settings, settings.axis_list()[0])
    assert setup.terms is not None and setup.terms.initial == (start, 0.0)
    report = tune(log, None, None, None, None, progress=False)
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0


def test_a_record_with_no_torque_is_refused_not_a_traceback() -> None:
    """A geared arm's commissioning crashed on ``y @ y`` = 0 (ZeroDivisionError)."""
    x = np.concatenate((np.linspace(0.0, 1.0, 2000), np.linspace(1.0, 0.0, 2000)))
    with pytest.raises(NotIdentifiable):
        identify(x, np.zeros_like(x), DT, Q)


def test_a_zero_terms_config_is_none() -> None:
    assert replace(AxisTerms(), load=False).any is False
    assert AxisTerms(cogging_periods=3, cogging_harmonics=2).names() == [
        "cogging1_sin",
        "cogging1_cos",
        "cogging2_sin",
        "cogging2_cos",
    ]


def test_a_torque_constant_that_is_off_is_estimated_where_the_input_excites_it() -> None:
    """A lead screw whose motor gives 0.85 of the torque asked, under a load of 0.02 N m: at
    5 Hz (large inputs) both estimates land, and the error falls to under half."""
    from emulator.offline.simulate import plant_and_controller

    screw = SCREW
    errors = []
    for terms in (AxisTerms(load=True), AxisTerms(load=True, torque_gain=True)):
        scenario = sine_on(screw, 1.0, terms, 10.0, (0.4, 5.0))
        plant, ctrl = plant_and_controller(scenario)
        square = 0.0
        for k in range(scenario.ticks):
            x1 = plant.position
            torque = ctrl.step(round(x1 / Q) * Q)
            if k >= scenario.ticks // 2:
                square += (ctrl.r - x1) ** 2
            plant.step(torque, DT)
        errors.append(math.sqrt(square / (scenario.ticks // 2)))
    assert ctrl.terms is not None
    load, gain = ctrl.terms.estimates
    assert screw.inertia * load == pytest.approx(0.02, rel=0.05)
    assert 1.0 + gain == pytest.approx(0.85, rel=0.02)
    assert errors[1] < 0.5 * errors[0], errors  # 4.2e-4 to 8e-5 here
