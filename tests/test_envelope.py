"""The envelope an axis is kept in (drive.core.envelope): braking before the window's
edge, a stop outside it, the speed and slew limits, and the runaway check, in simulated
time against the emulator's plants; then through the loop, on the emulated drive."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
import pytest

import drive
from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.encoder import position_to_counts, quantum
from drive.core.envelope import Envelope, EnvelopeConfig, EnvelopeStop
from drive.core.observer import ObserverParams, ObserverState
from drive.core.reference import Chirp, Constant, Sine, StepRamp, span
from drive.errors import ConfigError, SafetyFault
from drive.settings.controller import load_settings
from drive.settings.plant import CoulombFriction, Mechanics, PlantFields
from emulator.plants import plant_of

BITS = 16
Q = quantum(BITS)
BLDC = {"inertia": 1e-4, "coulomb": CoulombFriction(1e-5, 0.02, 100.0)}


@dataclass
class Trace:
    """One offline run, sample by sample; ``stop``: the envelope's stop, if one came."""

    position: list[float] = field(default_factory=list)
    torque: list[float] = field(default_factory=list)
    saturated: list[bool] = field(default_factory=list)
    stop: SafetyFault | None = None
    ctrl: AdaptiveController | None = None


def run(
    reference: Any,
    envelope: EnvelopeConfig | None,
    seconds: float = 2.0,
    limit: float = 0.2,
    x0: float = 0.0,
    v0: float = 0.0,
    direction: int = 1,
    inertia: float = 1e-4,
    friction: CoulombFriction = BLDC["coulomb"],  # type: ignore[assignment]
) -> Trace:
    """The controller (told the true inertia) against the Coulomb plant, offline."""
    cfg = ControllerConfig(
        observer=ObserverParams(k1=3.0, vartheta=100.0),
        inertia=inertia,
        torque_limit=limit,
        initial="estimates",
        initial_estimates=ObserverState(v0, friction.viscous / inertia, friction.coulomb / inertia),
        position_quantum=Q,
        envelope=envelope,
    )
    ctrl = AdaptiveController(cfg, reference)
    plant = plant_of(
        PlantFields(
            plant="coulomb", inertia=inertia, coulomb=friction, mechanics=Mechanics(direction=direction)
        )  # type: ignore[arg-type]
    )
    plant.reset(x0, v0)
    trace = Trace(ctrl=ctrl)
    for _ in range(round(seconds * 1e3)):
        y = position_to_counts(plant.position, BITS) * Q
        try:
            u = ctrl.step(y)
        except SafetyFault as exc:
            trace.stop = exc
            break
        trace.position.append(plant.position)
        trace.torque.append(u)
        trace.saturated.append(ctrl.saturated)
        plant.step(u, 1e-3)
    return trace


WINDOW = EnvelopeConfig(window=(-1.0, 1.0), count=Q)


@pytest.mark.parametrize("v0", [5.0, 20.0, 40.0])
@pytest.mark.parametrize("target", [1.5, 3.0])
def test_the_loop_brakes_before_the_window_s_edge(v0: float, target: float) -> None:
    """A law that drives the axis at its torque limit towards a point beyond the edge
    (as an overshoot or a wrong inertia would), from a start towards it at up to 40 rad/s:
    without the envelope it passes the edge; with it the axis stops inside, braked."""
    free = run(Constant(target), None, v0=v0)
    assert max(free.position) > 1.2
    kept = run(Constant(target), WINDOW, v0=v0)
    assert kept.stop is None
    assert max(kept.position) < 1.0
    assert kept.ctrl is not None and kept.ctrl.envelope is not None and kept.ctrl.envelope.braking > 0


def test_braking_stops_within_the_distance_it_predicts() -> None:
    """Full braking from speed v stops within the distance the envelope predicts for it
    (J v^2 / (2 T), the held sample, the margins), on a frictionless axis (friction only
    shortens it): with the window's edge at that distance and a law that pushes past it,
    the envelope brakes from the first sample and the axis stops inside, no sooner than
    full braking can stop it and using most of the distance (the prediction is not loose)."""
    frictionless = CoulombFriction(0.0, 0.0, 100.0)
    for v0 in (2.0, 10.0, 30.0):
        predicted = Envelope(EnvelopeConfig(window=(-10.0, 1.0), count=Q), 1e-3, 1e-4, 0.2).stopping_distance(
            v0, 0.0
        )
        trace = run(
            Constant(5.0), EnvelopeConfig(window=(-10.0, predicted), count=Q), v0=v0, friction=frictionless
        )
        assert trace.stop is None
        assert trace.ctrl is not None and trace.ctrl.envelope is not None and trace.ctrl.envelope.braking > 0
        physics = 1e-4 * v0**2 / (2 * 0.2)  # full braking at once, no margin
        assert physics <= max(trace.position) <= predicted
        assert max(trace.position) >= 0.7 * predicted
        free = run(Constant(5.0), None, v0=v0, friction=frictionless)
        assert max(free.position) > predicted  # the law alone goes past the edge


def test_a_position_outside_the_window_is_a_named_stop() -> None:
    trace = run(Constant(0.0), WINDOW, x0=1.2)
    assert trace.stop is not None and not trace.torque  # the first position: no command at all
    read = position_to_counts(1.2, BITS) * Q
    assert (
        str(trace.stop)
        == f"position {read:.6g} rad outside the window [-1, 1] at sample 0 (estimated speed 0 rad/s)"
    )


def test_beyond_the_speed_limit_no_torque_speeds_the_axis_up_and_beyond_its_tolerance_it_stops() -> None:
    fast = run(
        Sine(amplitude=1.0, frequency=2.0), EnvelopeConfig(speed_limit=5.0, speed_tolerance=1e6, count=Q)
    )
    assert fast.stop is None
    assert fast.ctrl is not None
    free = run(Sine(amplitude=1.0, frequency=2.0), None)
    speeds = np.diff(free.position) * 1e3
    assert np.max(np.abs(speeds)) > 10.0  # the reference asks for 12.6 rad/s
    kept = np.diff(fast.position) * 1e3
    assert np.max(np.abs(kept)) < 7.0  # at most the limit and one sample's push past it
    stopped = run(Sine(amplitude=1.0, frequency=2.0), EnvelopeConfig(speed_limit=5.0, count=Q))
    assert stopped.stop is None  # the limit keeps the axis within its tolerance: no stop
    assert np.max(np.abs(np.diff(stopped.position))) * 1e3 < 7.0
    overshoot = run(Constant(0.0), EnvelopeConfig(speed_limit=5.0, count=Q), v0=20.0)
    assert overshoot.stop is not None
    assert str(overshoot.stop).startswith("estimated speed 20 rad/s beyond 1.2 x the speed limit 5 rad/s")


def test_the_command_moves_no_faster_than_the_slew_limit() -> None:
    slew = 5.0  # N m/s: 0.005 N m a sample
    trace = run(Constant(0.5), EnvelopeConfig(torque_slew=slew, count=Q))
    steps = np.abs(np.diff([0.0, *trace.torque]))
    assert np.max(steps) <= slew * 1e-3 * (1 + 1e-12)
    free = run(Constant(0.5), None)
    assert np.max(np.abs(np.diff([0.0, *free.torque]))) > 2 * slew * 1e-3  # the law alone jumps


@pytest.mark.parametrize(("inertia", "limit"), [(1e-4, 0.2), (1.0, 100.0), (1e-3, 0.5)])
def test_a_reversed_encoder_is_stopped_within_20_samples_of_the_runaway(inertia: float, limit: float) -> None:
    friction = CoulombFriction(0.01 * limit, 0.1 * limit, 100.0)
    ref = Sine(amplitude=0.5, frequency=0.5)
    trace = run(ref, EnvelopeConfig(count=Q), direction=-1, inertia=inertia, limit=limit, friction=friction)
    assert isinstance(trace.stop, EnvelopeStop), trace.stop
    start = trace.saturated.index(True)  # the runaway's torque saturates from here on
    assert all(trace.saturated[start:])
    assert len(trace.torque) - start <= 20  # the stop's zero answers the next sample
    said = str(trace.stop)
    assert said.startswith(f"runaway at sample {len(trace.torque)}: for ")
    assert "the position accelerated against the torque (it moved -" in said
    unchecked = EnvelopeConfig(runaway_samples=0, count=Q)
    free = run(ref, unchecked, direction=-1, inertia=inertia, limit=limit, friction=friction)
    assert not isinstance(free.stop, EnvelopeStop)  # it runs on, until the observer diverges
    assert min(free.position) < min(trace.position) - 1.0


@pytest.mark.parametrize(
    ("name", "reference", "v0"),
    [
        ("a step at the torque limit", Constant(5.0), 0.0),
        ("a reference faster than the limit allows", Sine(amplitude=2.0, frequency=3.0), 0.0),
        ("braking a fast start", Constant(0.0), 40.0),
        ("a fast chirp", Chirp(amplitude=3.0, rate=2.0), 0.0),
    ],
)
def test_healthy_motion_at_the_torque_limit_is_no_runaway(name: str, reference: Any, v0: float) -> None:
    trace = run(reference, EnvelopeConfig(count=Q), limit=0.03, v0=v0, seconds=5.0)
    assert sum(trace.saturated) > 20, f"{name}: never at the limit, so it proves nothing"
    assert trace.stop is None, f"{name}: {trace.stop}"


@pytest.mark.parametrize(
    ("reference", "duration"),
    [
        (Chirp(amplitude=1.0, rate=0.01), 5.0),
        (Chirp(amplitude=-0.7, rate=0.3), 40.0),
        (Sine(amplitude=0.5, frequency=0.5, offset=0.2), 0.6),
        (Sine(amplitude=0.5, frequency=-0.3, offset=0.0), 4.0),
        (Sine(amplitude=0.5, frequency=0.5), 100.0),
        (StepRamp(step=1.0, ramp_start=2.0, slope=-0.5), 9.0),
        (Constant(0.3), 1.0),
    ],
)
def test_a_reference_s_span_is_exact(reference: Any, duration: float) -> None:
    values = [reference(t)[0] for t in np.linspace(0.0, duration, 200001)]
    lo, hi = span(reference, duration)
    assert lo == pytest.approx(min(values), abs=1e-6) and hi == pytest.approx(max(values), abs=1e-6)


def test_a_ramp_for_ever_spans_everything() -> None:
    assert span(StepRamp(slope=0.1), None) == (1.0, math.inf)
    assert span(Sine(amplitude=2.0), None) == (-2.0, 2.0)


def test_a_reference_that_leaves_the_window_is_refused_before_anything_runs() -> None:
    envelope = {"window": [-0.5, 0.5]}
    with pytest.raises(ConfigError) as refused:
        load_settings(None, {"duration_s": 40, "controller": {"envelope": envelope}})
    assert str(refused.value) == (
        "the command line: controller.envelope.window: the reference reaches [-1, 1] rad in 40 s, "
        "outside the window [-0.5, 0.5]: scale the reference into it, or widen the window"
    )
    inside = {"duration_s": 10, "reference": {"type": "sine", "params": {"amplitude": 0.4}}}
    assert load_settings(None, {**inside, "controller": {"envelope": envelope}}).duration_s == 10
    axes = {
        "profile": "odrive",
        "axes": [{"node_id": 1}, {"node_id": 2, "controller": {"envelope": envelope}}],
    }
    with pytest.raises(ConfigError, match=r"^the command line: axes\[1\]\.controller\.envelope\.window: "):
        load_settings(None, axes)
    with pytest.raises(
        ConfigError, match=r"window: expected \[low, high\] with low < high, got \[1\.0, 0\.0\]"
    ):
        load_settings(None, {"controller": {"envelope": {"window": [1.0, 0.0]}}})


def _emulated(
    motor: dict[str, Any], settings: dict[str, Any]
) -> tuple[dict[str, Any], list[tuple[int, float]]]:
    """A run through the Python API on the in-process emulator playing ``motor``; its
    summary and the drive's (sample, applied torque) at every sample."""
    bus = can.Bus(interface="emulator", **motor)
    seen: list[tuple[int, float]] = []
    bus.nodes[0].on_sample = lambda node: seen.append((node.sample, node.applied))  # type: ignore[attr-defined]
    try:
        loop = drive.Loop(bus, settings)
        try:
            with loop:
                loop.run()
        except drive.SafetyFault:
            pass
        return loop.summary().as_dict(), seen
    finally:
        bus.shutdown()


BLDC_MOTOR = {
    "plant": "coulomb",
    "inertia": 1e-4,
    "coulomb": {"viscous": 1e-5, "coulomb": 0.02},
    "initial_position": 0.0,
    "initial_velocity": 0.0,
}
BLDC_CONTROLLER = {
    "duration_s": 3.0,
    "log": {"file": None},
    "controller": {
        "k1": 3.0,
        "inertia": 1e-4,
        "torque_limit": 0.2,
        "initial_theta1": 0.1,
        "initial_theta2": 200.0,
    },
    "reference": {"type": "sine", "params": {"amplitude": 0.5, "frequency": 0.5}},
}


def test_on_the_emulated_drive_a_reversed_encoder_meets_zero_torque_within_20_samples() -> None:
    out, seen = _emulated({**BLDC_MOTOR, "mechanics": {"direction": -1}}, BLDC_CONTROLLER)
    assert out["error"] is not None and out["error"].startswith("runaway at sample ")
    applied = [t for _, t in seen]
    start = next(i for i, t in enumerate(applied) if abs(t) >= 0.2 * (1 - 1e-6))
    zero = next(i for i in range(start, len(applied)) if applied[i] == 0.0)
    assert zero - start <= 20, (start, zero)


def test_on_the_emulated_drive_the_envelope_holds_the_bldc_s_run_untouched() -> None:
    """The example BLDC's own run with a window around its reference and limits above its
    needs: no stop, no braking."""
    envelope = {"window": [-1.0, 1.0], "speed_limit": 10.0, "torque_slew": 100.0}
    settings = {**BLDC_CONTROLLER, "controller": {**BLDC_CONTROLLER["controller"], "envelope": envelope}}
    out, _ = _emulated(BLDC_MOTOR, settings)
    assert out["error"] is None and out["stop_reason"] == "duration reached"
    assert out["envelope_braking"] == 0
    assert out["rms_tracking_error"] < 0.01


@pytest.mark.parametrize("profile", ["builtin", "odrive", "cia402"])
def test_a_drive_already_outside_its_window_is_given_no_torque(profile: str) -> None:
    """The first position stops the run before the first command."""
    envelope = {"window": [-1.0, 1.0]}
    settings = {
        **BLDC_CONTROLLER,
        "profile": profile,
        "node_id": 1,
        "controller": {**BLDC_CONTROLLER["controller"], "envelope": envelope},
        "reference": {"type": "constant", "params": {"value": 0.0}},
    }
    out, seen = _emulated({**BLDC_MOTOR, "profile": profile, "node_id": 1, "initial_position": 1.5}, settings)
    read = f"{position_to_counts(1.5, BITS) * Q:.6g}"
    said = f"position {read} rad outside the window [-1, 1] at sample 0 (estimated speed 0 rad/s)"
    assert out["error"] == said
    assert all(t == 0.0 for _, t in seen)  # (a CiA 402 drive, stepped by SYNC, took no step)


def test_the_emulator_s_offline_loop_keeps_the_same_envelope() -> None:
    """``emulator.offline.simulate``'s Python API: the controller's configuration carries the envelope."""
    from emulator.offline.simulate import Scenario, simulate

    cfg = ControllerConfig(
        inertia=1.0, torque_limit=10.0, initial="estimates", envelope=EnvelopeConfig(count=Q)
    )
    reversed_axis = PlantFields(plant="coulomb", inertia=1.0, mechanics=Mechanics(direction=-1))
    scenario = Scenario(
        plant="coulomb", duration=20.0, controller=cfg, encoder_bits=BITS, model=reversed_axis
    )
    with pytest.raises(
        EnvelopeStop, match=r"^runaway at sample \d+: for \d+ samples the torque was saturated"
    ):
        simulate(scenario)
    windowed = ControllerConfig(
        inertia=1.0, torque_limit=10.0, envelope=EnvelopeConfig(window=(-0.5, 0.5), count=Q)
    )
    # the paper's chirp of +-1 rad in a window of +-0.5 (the settings refuse that reference; the
    # core is asked anyway): braked at each edge, never past it, and no runaway
    kept = simulate(Scenario(plant="coulomb", duration=20.0, controller=windowed, encoder_bits=BITS))
    assert np.max(np.abs(kept.series["x1"])) < 0.5
    assert np.max(np.abs(kept.series["r"])) > 0.9
