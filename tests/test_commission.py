"""``drive commission``: the direction, the inertia and the friction of an unknown axis from
its positions alone, offline on every plant and through the loop on every profile; the
settings it writes run the axis as well as the true inertia does."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import yaml

import drive
import drive.protocol.states
from drive.core.commissioning import CommissionStop, Plan
from drive.core.encoder import quantum
from drive.core.identify import NotIdentifiable, identify
from drive.settings.plant import Mechanics, PlantFields
from emulator.offline.simulate import commission_offline
from tests.conftest import run_cli

BITS = 16
Q = quantum(BITS)


def offline(
    plant: str, inertia: float, limit: float, window: tuple[float, float] = (-1.0, 1.0), **mechanics: Any
):
    """The commissioning against the plant at 1 kHz (the paper's friction), no bus."""
    model = PlantFields(plant=plant, inertia=inertia, initial_position=0.0, mechanics=Mechanics(**mechanics))  # type: ignore[arg-type]
    return commission_offline(model, Plan(limit, window, 1e-3, Q), BITS)


# (inertia, torque limit): the paper's friction (1 N m Coulomb, 0.4 N m s/rad viscous) on each
AXES = [(0.001, 5.0), (1.0, 10.0), (50.0, 100.0)]
ADDED = [
    ("as is", {}),
    ("a load", {"load_torque": 0.3}),
    ("gravity", {"gravity_torque": 0.5}),
    ("cogging", {"cogging_torque": 0.3, "cogging_periods": 6}),
]


@pytest.mark.parametrize("plant", ["coulomb", "lugre"])
@pytest.mark.parametrize(("inertia", "limit"), AXES)
@pytest.mark.parametrize(("name", "mechanics"), ADDED)
def test_the_inertia_within_5_percent_and_coulomb_within_20_on_every_plant(
    plant: str, inertia: float, limit: float, name: str, mechanics: dict[str, Any]
) -> None:
    script = offline(plant, inertia, limit, **mechanics)
    assert script.direction == 1
    x, u = script.record()
    assert np.nanmax(np.abs(x)) < 0.8  # within the room it was given
    if name in ("cogging", "gravity") and inertia == 0.001:
        # on a light axis, which friction's viscous part rules within 2.5 samples, a torque
        # that changes with the position hides the inertia: the fit says so, not a guess
        with pytest.raises(NotIdentifiable, match=r"the inertia is .*a relative error above 2%"):
            identify(x, u, 1e-3, Q)
        return
    found = identify(x, u, 1e-3, Q)
    assert found.inertia == pytest.approx(inertia, rel=0.05), found
    if plant == "coulomb" and name in ("as is", "a load"):
        assert found.coulomb == pytest.approx(1.0, rel=0.2), found
    if name == "a load":
        assert found.load == pytest.approx(0.3, rel=0.2), found


@pytest.mark.parametrize("plant", ["coulomb", "lugre"])
@pytest.mark.parametrize(("name", "mechanics"), ADDED)
def test_gravity_and_cogging_are_found_where_the_axis_has_them_and_nowhere_else(
    plant: str, name: str, mechanics: dict[str, Any]
) -> None:
    """From the same record as the inertia: the torques of the position, each kept only
    where it stands out of the fit's errors; with them, the friction is refitted right."""
    from drive.core.identify_terms import find_terms

    x, u = offline(plant, 1.0, 10.0, **mechanics).record()
    found = find_terms(x, u, 1e-3, Q, least=0.02)
    assert found.fit.inertia == pytest.approx(1.0, rel=0.05)
    if plant == "coulomb":
        assert found.fit.coulomb == pytest.approx(1.0, rel=0.1), found
    # this excitation travels half a radian: half a period of a 6-period cogging, which no
    # fit can tell from gravity, so N is not claimed; a term found is held to the torque of
    # the position over the positions the axis took (one left out is the run's to estimate)
    assert found.cogging_periods == 0
    if found.gravity is None:
        return
    seen = np.linspace(np.nanmin(x), np.nanmax(x), 50)
    truth = mechanics.get("load_torque", 0.0) + mechanics.get("gravity_torque", 0.0) * np.sin(seen)
    truth += mechanics.get("cogging_torque", 0.0) * np.sin(mechanics.get("cogging_periods", 0) * seen)
    a, b = found.gravity or (0.0, 0.0)
    said = found.fit.load + a * np.sin(seen) + b * np.cos(seen)
    assert "gravity_torque" in mechanics or "cogging_torque" in mechanics, found  # none invented
    off = np.max(np.abs(said - truth))
    if "cogging_torque" in mechanics:  # taken for gravity: nearer the truth than no term, no more
        assert off < 0.7 * np.max(np.abs(truth - np.mean(truth))), (found, off)
    else:
        assert off < 0.03, (found, off)


def test_a_gimbal_motors_cogging_and_an_arms_gravity_are_written_started_where_measured() -> None:
    """The axes of the real-axes benchmark that commissioning could not measure: a gimbal
    motor whose brake ended as it turned back at metres a second (it left its room), and
    an arm, whose gravity the fit took for negative Coulomb friction."""
    from dataclasses import replace

    from drive.core.identify_terms import find_terms
    from drive.runtime.commission import commissioned_settings
    from drive.settings.controller import load_settings
    from scripts.real_axes_bench import AXES as BENCH

    settings = load_settings(None, {})
    for name, terms in (("gimbal", "cogging1_sin"), ("arm", "gravity_sin")):
        axis = BENCH[name]
        model = replace(axis.model, initial_position=0.0)
        x, u = commission_offline(model, Plan(axis.torque_limit, (-1.0, 1.0), 1e-3, Q), BITS).record()
        found = find_terms(x, u, 1e-3, Q, least=0.002 * axis.torque_limit)
        j = found.fit.inertia
        assert j == pytest.approx(axis.model.inertia, rel=0.02)
        written = commissioned_settings(None, {}, {}, settings, found.fit, axis.torque_limit, (-1, 1), found)
        said = written["controller"]["terms"]
        truth = model.mechanics.cogging_torque or model.mechanics.gravity_torque
        assert said["initial"][terms] * j == pytest.approx(truth, rel=0.03), said
        assert said.get("cogging_periods", 0) == model.mechanics.cogging_periods
        assert said.get("gravity", False) == bool(model.mechanics.gravity_torque)
    friction = BENCH["arm"].model.lugre
    assert found.fit.coulomb == pytest.approx(friction.fc, rel=0.1)  # was -0.013 without gravity


def test_the_breakaway_is_the_static_friction_each_way() -> None:
    """A slow ramp from rest each way: LuGre friction breaks away at its static level (the
    arm's is 1.5 times its Coulomb), and the paper's Coulomb model, which has no static
    friction (tanh), moves before its Coulomb level."""
    from dataclasses import replace

    from scripts.real_axes_bench import AXES as BENCH

    arm = BENCH["arm"]
    model = replace(arm.model, initial_position=0.0)
    up, down = commission_offline(model, Plan(arm.torque_limit, (-1.0, 1.0), 1e-3, Q), BITS).breakaway
    assert up == pytest.approx(arm.model.lugre.fs, rel=0.1) and down == pytest.approx(
        arm.model.lugre.fs, rel=0.15
    )
    assert min(up, down) > arm.model.lugre.fc
    up, down = offline("lugre", 1.0, 10.0).breakaway  # fs 1.5 N m
    assert up == pytest.approx(1.5, rel=0.05) and down == pytest.approx(1.5, rel=0.05)
    up, down = offline("coulomb", 1.0, 10.0).breakaway  # Fc 1 N m
    assert 0.0 < up < 0.5 and 0.0 < down < 0.5


def test_a_breakaway_well_above_coulomb_raises_the_observers_gain_and_tracks_closer() -> None:
    """An arm whose static friction is 2.5 times its Coulomb level: the breakaway's ramp
    goes on past half again the probe that crept it away (it stopped there, NaN, before),
    the written k1 rises above the bandwidth, and the slow sine tracks closer for it.  On
    the arm of the mild friction, k1 stays the bandwidth."""
    from dataclasses import replace

    from drive.core.laws import STICTION_GAIN
    from scripts.real_axes_bench import AXES as BENCH
    from scripts.real_axes_bench import commissioned, law_rms

    sticky = BENCH["sticky"]
    up, down = commission_offline(
        replace(sticky.model, initial_position=0.0), Plan(sticky.torque_limit, (-1.0, 1.0), 1e-3, Q), BITS
    ).breakaway
    assert 1.5 * sticky.model.lugre.fc < min(up, down) <= max(up, down) < sticky.model.lugre.fs, (up, down)
    raised, mild = commissioned(sticky), commissioned(BENCH["arm"])
    assert not isinstance(raised, str) and not isinstance(mild, str)
    w = raised.gains.alpha2 / 3.0
    assert 2.0 * w < raised.observer.k1 <= STICTION_GAIN * w, (raised.observer.k1, w)
    assert mild.observer.k1 == pytest.approx(mild.gains.alpha2 / 3.0, rel=0.02)
    plain = replace(raised, observer=replace(raised.observer, k1=w))
    ours, before = law_rms(sticky, 0.1, 10.0, raised), law_rms(sticky, 0.1, 10.0, plain)
    assert ours < 0.8 * before, (ours, before)


def test_the_observers_gain_is_the_bandwidth_unless_a_breakaway_asks_for_more() -> None:
    from drive.core.laws import OBSERVER_RATE_SHARE, STICTION_GAIN, observer_gain

    w, h, q = 200.0, 1e-3, 1e-4
    assert observer_gain(w, h, q, 1e-3, 0.02, math.nan) == w  # not measured
    assert observer_gain(w, h, q, 1e-3, 0.02, 0.015) == w  # below Coulomb: the model's tanh
    assert observer_gain(w, h, q, 1e-3, 0.02, 0.0201) == w  # a little above: the counts' noise wins
    assert observer_gain(w, h, q, 1e-3, 0.02, 1.0) == STICTION_GAIN * w
    assert observer_gain(70.0, 4e-3, q, 1e-3, 0.02, 1.0) == OBSERVER_RATE_SHARE / 4e-3  # k1 h held
    between = observer_gain(w, h, q, 1e-3, 0.02, 0.03)
    assert w < between < STICTION_GAIN * w


@pytest.mark.parametrize(("inertia", "limit"), AXES)
def test_a_reversed_encoder_is_found_and_nothing_is_identified(inertia: float, limit: float) -> None:
    script = offline("coulomb", inertia, limit, direction=-1)
    assert script.direction == -1 and script.phase == "direction"


def test_a_window_it_cannot_stay_in_is_a_stop() -> None:
    with pytest.raises(CommissionStop, match=r"the window leaves .* too little to commission in"):
        offline("coulomb", 1.0, 10.0, window=(-0.001, 1.0))
    with pytest.raises(CommissionStop, match=r"position 0 rad is outside the window \[0.5, 1\]"):
        offline("coulomb", 1.0, 10.0, window=(0.5, 1.0))


def test_a_load_heavier_than_every_pulse_is_refused() -> None:
    with pytest.raises(CommissionStop, match=r"a load or gravity larger|left the room .* direction phase"):
        offline("coulomb", 1.0, 10.0, load_torque=9.0)


def test_friction_that_holds_the_axis_is_a_stop() -> None:
    # LuGre's stiction (1.5 N m) holds against 80 % of 1 N m; the paper's smooth Coulomb
    # model has none, and creeps under any torque
    with pytest.raises(CommissionStop, match=r"pulses up to 80% of the torque limit \(1 N m\) did not move"):
        offline("lugre", 1.0, 1.0)


# --- through the loop, on the emulated drive ---------------------------------------------

BLDC = {"plant": "coulomb", "inertia": 1e-4, "coulomb": {"viscous": 1e-5, "coulomb": 0.02}}


def _on_emulator(
    tmp_path: Path, motor: dict[str, Any], settings: dict[str, Any], limit: float, window: tuple[float, float]
) -> tuple[drive.Commissioned, list[float]]:
    bus = can.Bus(interface="emulator", initial_position=0.0, initial_velocity=0.0, **motor)
    applied: list[float] = []
    bus.nodes[0].on_sample = lambda node: applied.append(node.applied)  # type: ignore[attr-defined]
    try:
        found = drive.commission(
            bus,
            {"log": {"file": None}, **settings},
            torque_limit=limit,
            window=window,
            out=tmp_path / "commissioned.yaml",
            log=tmp_path / "commission.blf",
        )
    finally:
        bus.shutdown()
    return found, applied


PROFILES = [("builtin", 0), ("odrive", 3), ("cia402", 5)]


@pytest.mark.parametrize(("profile", "node"), PROFILES)
def test_commissioned_on_every_profile_then_run_as_well_as_the_true_inertia(
    tmp_path: Path, profile: str, node: int
) -> None:
    where = {"profile": profile, "node_id": node}
    found, applied = _on_emulator(tmp_path, {**BLDC, **where}, where, 0.2, (-3.0, 3.0))
    assert found.error is None, found.error
    assert found.direction == "right"
    assert found.inertia == pytest.approx(1e-4, rel=0.05)
    assert found.coulomb == pytest.approx(0.02, rel=0.2)
    assert applied[-1] == 0.0  # the script ends at rest, at zero torque
    written = tmp_path / "commissioned.yaml"
    assert found.settings == str(written)
    assert (tmp_path / "commission.blf").stat().st_size > 0
    # the written file asks for SCHED_FIFO, as every example does (a loaded machine overran)
    assert yaml.safe_load(written.read_text())["realtime"] == {"fifo_priority": 40}
    # the gains the axis allows at 1 kHz: 0.3 of the rate, half that where the drive takes a
    # command a SYNC late (CiA 402)
    gains = yaml.safe_load(written.read_text())["controller"]
    assert gains["bandwidth"] == gains["k1"] == (150.0 if profile == "cia402" else 300.0)
    logged = drive.read_log(tmp_path / "commission.blf", {"profile": profile, "node_id": node})
    assert len(logged.position) > 1000  # the log holds what it measured from

    def run(inertia: float | None) -> float:
        """10 s of the written settings on the same motor; ``inertia``: the true one instead."""
        settings = yaml.safe_load(written.read_text())
        settings.pop("bus", None)  # the emulator's bus is opened here
        settings["duration_s"] = 10.0
        if inertia is not None:
            settings["controller"]["inertia"] = inertia
        bus = can.Bus(interface="emulator", initial_position=0.0, initial_velocity=0.0, **BLDC, **where)
        try:
            with drive.Loop(bus, settings) as loop:
                loop.run()
            out = loop.summary()
        finally:
            bus.shutdown()
        assert out.error is None, out.error
        return out.rms_tracking_error

    commissioned, true = run(None), run(1e-4)
    assert commissioned <= 2.0 * true, (commissioned, true)


@pytest.mark.parametrize(("profile", "node"), PROFILES)
def test_a_reversed_encoder_is_reported_with_the_setting_that_fixes_it(
    tmp_path: Path, profile: str, node: int
) -> None:
    where = {"profile": profile, "node_id": node}
    motor = {**BLDC, **where, "mechanics": {"direction": -1}}
    found, applied = _on_emulator(tmp_path, motor, where, 0.2, (-3.0, 3.0))
    assert found.direction == "reversed" and found.settings is None
    assert found.error is not None and found.error.startswith("the encoder counts against the torque")
    assert found.fix is not None and found.fix in found.error
    assert not (tmp_path / "commissioned.yaml").exists()
    assert applied[-1] == 0.0


def test_a_stop_asked_midway_leaves_zero_torque_and_no_settings(tmp_path: Path) -> None:
    bus = can.Bus(interface="emulator", initial_position=0.0, initial_velocity=0.0, **BLDC)
    stop = threading.Event()
    applied: list[float] = []

    def record(node: Any) -> None:
        applied.append(node.applied)
        if len(applied) == 2000:
            stop.set()  # as Ctrl-C sets it

    bus.nodes[0].on_sample = record  # type: ignore[attr-defined]
    try:
        found = drive.commission(
            bus, {"log": {"file": None}}, torque_limit=0.2, window=(-3.0, 3.0), out=tmp_path / "c.yaml",
            log=tmp_path / "c.blf", stop=stop,
        )  # fmt: skip
    finally:
        bus.shutdown()
    assert found.error is not None and found.error.startswith("stopped before the commissioning finished")
    node = bus.nodes[0]  # type: ignore[attr-defined]
    assert any(t != 0.0 for t in applied[:2000])
    assert node.applied == 0.0 and node.state == drive.protocol.states.DriveState.DISABLED
    assert not (tmp_path / "c.yaml").exists() and (tmp_path / "c.blf").stat().st_size > 0


def test_the_command_line_commissions_and_refuses_by_one_line(tmp_path: Path) -> None:
    config = tmp_path / "drive.yaml"
    motor = {
        "interface": "emulator",
        "channel": "default",
        **BLDC,
        "initial_position": 0.0,
        "initial_velocity": 0.0,
    }
    config.write_text(json.dumps({"bus": motor}))
    out, log = tmp_path / "c.yaml", tmp_path / "c.blf"
    args = ["-m", "drive", "commission", "--config", str(config), "--out", str(out), "--log", str(log)]
    ok = run_cli(*args, "--torque-limit", "0.2", "--window", "-3", "3", "--json")
    assert ok.returncode == 0, ok.stderr
    said = json.loads(ok.stdout)
    assert said["direction"] == "right" and said["inertia"] == pytest.approx(1e-4, rel=0.05)
    written = yaml.safe_load(out.read_text())["controller"]
    assert written["inertia"] == pytest.approx(said["inertia"], rel=1e-5)  # what it said it measured
    assert written["inertia"] == pytest.approx(1e-4, rel=0.05)
    run = run_cli("-m", "drive", "run", "--config", str(out), "--duration", "2", "--json")
    assert run.returncode == 0, run.stderr
    tuned = run_cli("-m", "drive", "tune", str(log), "--json")  # the log it measured from is read
    assert tuned.returncode == 0, tuned.stderr
    assert json.loads(tuned.stdout)["candidates"]
    missing = run_cli(*args, "--window", "-3", "3")
    assert missing.returncode == 2 and "--torque-limit" in missing.stderr
    small = run_cli(*args, "--torque-limit", "0.2", "--window", "-0.001", "3")
    assert small.returncode == 1
    assert small.stderr.strip().splitlines()[-1].startswith("drive: error: the window leaves 0.001 rad")


def test_a_load_found_is_written_as_the_observers_load_term() -> None:
    """A load beyond 1 % of the torque limit is estimated on in the run (controller.terms.load),
    as the friction is; a smaller one, within what the fit tells from zero, is not."""
    from drive.core.identify import Identified
    from drive.runtime.commission import commissioned_settings
    from drive.settings.controller import load_settings

    settings = load_settings(None, {})

    def written(load: float) -> dict[str, Any]:
        found = Identified(1e-4, 1e-5, 0.02, load, 1e-4, 1e-3, 5.0, 100, 40.0)
        controller: dict[str, Any] = commissioned_settings(None, {}, {}, settings, found, 0.2, (-2.5, 2.5))[
            "controller"
        ]
        return controller

    assert written(0.01)["terms"] == {"load": True, "initial": {"load": 100.0}}  # from there, per unit J
    assert "terms" not in written(0.001)
