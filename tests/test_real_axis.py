"""Plants that real axes are: every plant's parameters and inertia from the settings, and
what a real axis adds (encoder direction, end stops, a load, gravity, cogging, a torque
constant that is off), held to exact solutions or to a stiff ODE solver."""

from __future__ import annotations

import math
from typing import Any

import can
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drive.errors import ConfigError
from drive.settings.emulator import EmulatorAxis, EmulatorSettings, load_emulator_settings
from drive.settings.plant import CoulombFriction, Mechanics, PlantFields
from emulator.plants import CoulombPlant, LuGrePlant, MechanicalAxis, Plant, plant_of
from tests.conftest import run_cli
from tests.paper_equations import plant_rhs

FRICTIONLESS = CoulombFriction(viscous=0.0, coulomb=0.0)


def run(plant: Plant, torque: float, seconds: float, dt: float = 1e-3) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(torque, dt)


def reference(fields: PlantFields, start: tuple[float, ...], torque: float, seconds: float) -> np.ndarray:
    """The plant ``fields`` describes, its equations written out again in the tests
    (tests/paper_equations.py), solved tightly from ``start``: its state at ``seconds``."""
    rhs = plant_rhs(fields)
    sol = solve_ivp(
        lambda _, x: rhs(list(x), torque),
        (0.0, seconds),
        list(start),
        method="Radau",
        rtol=1e-10,
        atol=1e-12,
    )
    assert sol.success
    return np.asarray(sol.y[:, -1])


def test_the_paper_s_plants_stay_bare_and_as_they_were() -> None:
    for name, kind in (("coulomb", CoulombPlant), ("lugre", LuGrePlant)):
        plant = plant_of(PlantFields(plant=name))  # type: ignore[arg-type]
        assert type(plant) is kind
        assert plant.params == kind().params  # type: ignore[attr-defined]


@pytest.mark.parametrize("inertia", [0.001, 1.0, 50.0])
def test_the_inertia_divides_the_torque(inertia: float) -> None:
    plant = plant_of(PlantFields(plant="coulomb", inertia=inertia, coulomb=FRICTIONLESS))
    plant.reset(0.0, 0.0)
    run(plant, 0.5 * inertia, 2.0)  # an acceleration of 0.5 rad/s^2 on every inertia
    assert plant.position == pytest.approx(0.5 * 0.5 * 2.0**2, rel=1e-9)
    assert plant.velocity == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("name", ["coulomb", "lugre", "hydraulic"])
def test_every_plant_takes_its_friction_and_inertia(name: str) -> None:
    fields = load_emulator_settings(
        None,
        {
            "plant": name,
            "inertia": 3.0,
            "coulomb": {"viscous": 0.2, "coulomb": 0.5},
            "lugre": {"sigma2": 0.2, "fc": 0.5, "fs": 0.8},
            "hydraulic": {"viscous": 0.2, "coulomb": 0.5},
        },
    )
    plant = plant_of(fields)
    assert plant.nominal_friction() == pytest.approx((0.2 / 3.0, 0.5 / 3.0))
    plant.reset(0.0, 0.3)
    start = plant.state()
    run(plant, 0.0, 0.2)
    assert plant.state() == pytest.approx(tuple(reference(fields, start, 0.0, 0.2)), abs=2e-4)


def test_a_reversed_encoder_reads_against_the_torque() -> None:
    plant = plant_of(PlantFields(plant="coulomb", mechanics=Mechanics(direction=-1)))
    plant.reset(0.2, 0.0)
    assert plant.position == pytest.approx(0.2)
    run(plant, 5.0, 0.5)
    assert plant.position < 0.2 and plant.velocity < 0.0


@pytest.mark.parametrize("inertia", [1e-4, 1.0, 50.0])
def test_an_end_stop_holds_the_axis_and_stays_stable(inertia: float) -> None:
    stiffness = 1e4
    mech = Mechanics(
        travel=[-1.0, 1.0], wall_stiffness=stiffness, wall_damping=2.0 * math.sqrt(stiffness * inertia)
    )
    plant = plant_of(PlantFields(plant="coulomb", inertia=inertia, coulomb=FRICTIONLESS, mechanics=mech))
    plant.reset(0.9, 0.0)
    torque = 50.0
    run(plant, torque, 5.0)
    assert plant.position == pytest.approx(1.0 + torque / stiffness, abs=1e-6)  # the wall holds it
    assert abs(plant.velocity) < 1e-6


def test_a_light_axis_hitting_a_stop_converges_to_the_fine_solution() -> None:
    """J = 1e-4 against a 1e4 N m/rad stop: omega 1e4 rad/s, ten times the sample rate.
    At 1 ms the sub-stepped axis lands where it lands stepped at 10 us (the stiff solvers
    take minutes over the wall's kink and the tanh of so light an axis)."""
    mech = Mechanics(travel=[-0.05, 0.05], wall_stiffness=1e4, wall_damping=0.5)
    model = PlantFields(
        plant="coulomb", inertia=1e-4, coulomb=CoulombFriction(0.001, 0.02, 100.0), mechanics=mech
    )
    coarse, fine = plant_of(model), plant_of(model)
    for p in (coarse, fine):
        p.reset(0.0, 0.0)
    run(coarse, 0.05, 0.1)
    run(fine, 0.05, 0.1, dt=1e-5)
    assert coarse.position == pytest.approx(fine.position, abs=1e-5)
    assert 0.05 < coarse.position < 0.06  # pressed into the stop, not through it
    assert math.isfinite(coarse.velocity) and abs(coarse.velocity) < 1.0


@pytest.mark.parametrize(
    "mech",
    [
        Mechanics(load_torque=0.3),
        Mechanics(gravity_torque=2.0),
        Mechanics(cogging_torque=0.2, cogging_periods=12),
        Mechanics(torque_gain=0.8, load_torque=-0.1, gravity_torque=0.5),
    ],
    ids=["load", "gravity", "cogging", "gain-load-gravity"],
)
def test_loads_cogging_and_the_torque_constant_match_the_stiff_solver(mech: Mechanics) -> None:
    plant = plant_of(PlantFields(plant="coulomb", inertia=0.5, mechanics=mech))
    plant.reset(0.3, 0.0)
    start = plant.state()
    run(plant, 1.5, 1.0)
    assert isinstance(plant, MechanicalAxis)
    x, v = reference(PlantFields(plant="coulomb", inertia=0.5, mechanics=mech), start, 1.5, 1.0)
    assert plant.state() == pytest.approx((x, v), abs=5e-3)  # the added torques held over a sample


def test_a_constant_load_is_held_by_its_own_torque() -> None:
    plant = plant_of(PlantFields(plant="coulomb", mechanics=Mechanics(load_torque=0.7)))
    plant.reset(0.0, 0.0)
    run(plant, 0.7, 1.0)
    assert plant.position == 0.0 and plant.velocity == 0.0


def test_a_pendulum_swings_at_its_own_frequency() -> None:
    inertia, mgl = 0.02, 0.5
    plant = plant_of(
        PlantFields(
            plant="coulomb", inertia=inertia, coulomb=FRICTIONLESS, mechanics=Mechanics(gravity_torque=mgl)
        )
    )
    plant.reset(0.01, 0.0)
    period = 2.0 * math.pi / math.sqrt(mgl / inertia)
    run(plant, 0.0, period)
    assert plant.position == pytest.approx(0.01, abs=2e-4)  # one swing, back where it began


def test_each_axis_of_several_plays_its_own_motor() -> None:
    s = EmulatorSettings(
        profile="odrive",
        axes=[
            EmulatorAxis(node_id=1, plant="coulomb", inertia=0.01),
            EmulatorAxis(node_id=2, inertia=40.0, mechanics=Mechanics(direction=-1)),
        ],
    )
    bus = can.Bus(
        interface="emulator",
        profile="odrive",
        axes=[
            {"node_id": 1, "plant": "coulomb", "inertia": 0.01},
            {"node_id": 2, "inertia": 40.0, "mechanics": {"direction": -1}},
        ],
    )
    try:
        plants = [n.plant for n in bus.nodes]  # type: ignore[attr-defined]
    finally:
        bus.shutdown()
    assert [a.inertia for a in s.per_axis()] == [0.01, 40.0]
    assert isinstance(plants[0], CoulombPlant) and plants[0].inertia == 0.01
    assert isinstance(plants[1], MechanicalAxis) and plants[1].direction == -1.0
    assert plants[1].plant.inertia == 40.0  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("overrides", "said"),
    [
        ({"mechanics": {"travel": [1.0]}}, r"mechanics\.travel: expected \[low, high\] with low < high"),
        ({"mechanics": {"cogging_torque": 0.1}}, r"mechanics\.cogging_periods: expected at least 1"),
        ({"lugre": {"fs": 0.5}}, r"lugre\.fs: expected at least fc \(1\), got 0\.5"),
        (
            {"axes": [{"node_id": 1, "inertia": 0}], "profile": "odrive"},
            r"axes\[0\]\.inertia: expected a number from 1e-09",
        ),
    ],
)
def test_a_motor_that_cannot_be_is_refused_by_its_key(overrides: dict[str, Any], said: str) -> None:
    with pytest.raises(ConfigError, match=said):
        load_emulator_settings(None, overrides)


def test_emulator_simulate_plays_the_motor_of_its_settings() -> None:
    """A small BLDC (J = 1e-4, 0.02 N m Coulomb) offline, the controller told its inertia."""
    args = [
        "-m",
        "emulator",
        "simulate",
        "--plant",
        "coulomb",
        "--duration",
        "5",
        "--json",
        "--initial",
        "estimates",
    ]
    motor = ["--set", "inertia=1e-4", "--set", "coulomb={viscous: 1e-5, coulomb: 0.02}", "--inertia", "1e-4"]
    proc = run_cli(*args, *motor, "--torque-limit", "1")
    assert proc.returncode == 0, proc.stderr
    import json

    summary = json.loads(proc.stdout)
    # the observer estimates friction per unit inertia: 0.02 / 1e-4 = 200 rad/s^2
    assert summary["theta2_hat"] == pytest.approx(200.0, rel=0.2)
    assert summary["max_abs_torque"] <= 1.0
    bad = run_cli(*args, "--set", "mechanics.direction=2")
    assert bad.returncode == 2
    assert (
        bad.stderr.strip()
        == "emulator: error: the command line: mechanics.direction: expected 1 or -1, got 2"
    )


def test_the_emulated_drive_calls_its_sample_seam_once_a_sample() -> None:
    """``DriveNode.on_sample``, the seam tests record the drive through (the compiled build
    calls no method set on an instance): once after each plant step, in order."""
    import drive

    bus = can.Bus(interface="emulator")
    seen: list[tuple[int, float]] = []
    bus.nodes[0].on_sample = lambda node: seen.append((node.sample, node.applied))  # type: ignore[attr-defined]
    try:
        with drive.Loop(bus, {"duration_s": 0.05, "controller": {"k1": 3.0}}) as loop:
            loop.run()
    finally:
        bus.shutdown()
    samples = [s for s, _ in seen]
    assert samples == list(range(1, len(samples) + 1)) and len(samples) >= 50
    assert any(t != 0.0 for _, t in seen)  # what the drive applied, the controller's commands
