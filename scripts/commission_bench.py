"""How well ``drive commission`` measures an axis, and how far the envelope lets one run
before it stops it: two markdown tables.

    python -m scripts.commission_bench

1. **Identification.**  The commissioning script and the fit (``drive.core``) against
   each plant at three inertias, as is and with what a real axis adds, offline at 1 kHz
   with a 16-bit encoder (``emulator.offline.simulate.commission_offline``), window +-1 rad; then
   ``drive commission`` itself through the loop on the in-process emulator for each
   profile, on the small BLDC, and ``drive run`` with the settings it wrote beside the
   same run given the true inertia.
2. **Stopping distance.**  The law pushing at its torque limit towards a point beyond the
   window's edge (what an overshoot or a wrong inertia asks), from a start already moving
   towards the edge: the speed where braking began, the distance the envelope predicted
   there beside the distance the axis took to stop, and how close to the edge it came.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Any

import can
import yaml

import drive
from drive.core.commissioning import CommissionStop, Plan
from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.encoder import quantum, reading
from drive.core.envelope import EnvelopeConfig
from drive.core.identify import NotIdentifiable
from drive.core.identify_terms import find_terms
from drive.core.observer import ObserverParams, ObserverState
from drive.core.reference import Constant
from drive.runtime.commission import TERM_SHARE
from drive.settings.plant import CoulombFriction, Mechanics, PlantFields
from emulator.offline.simulate import commission_offline
from emulator.plants import plant_of
from scripts._args import parse

BITS = 16
Q = quantum(BITS)
AXES = [(0.001, 5.0), (1.0, 10.0), (50.0, 100.0)]  # inertia, torque limit; the paper's friction
ADDED: dict[str, dict[str, Any]] = {
    "as is": {},
    "encoder reversed": {"direction": -1},
    "load 0.3 N m": {"load_torque": 0.3},
    "gravity 0.5 N m": {"gravity_torque": 0.5},
    "cogging 0.3 N m, 6 a turn": {"cogging_torque": 0.3, "cogging_periods": 6},
}
BLDC = {"plant": "coulomb", "inertia": 1e-4, "coulomb": {"viscous": 1e-5, "coulomb": 0.02}}


def identification_rows(quick: bool = False) -> list[str]:
    rows = []
    for plant in ("coulomb", "lugre")[: 1 if quick else None]:
        for inertia, limit in AXES[: 1 if quick else None]:
            for name, mechanics in list(ADDED.items())[: 1 if quick else None]:
                model = PlantFields(
                    plant=plant,  # type: ignore[arg-type]
                    inertia=inertia,
                    initial_position=0.0,
                    mechanics=Mechanics(**mechanics),
                )
                cells = _identify(model, Plan(limit, (-1.0, 1.0), 1e-3, Q))
                rows.append(f"| {plant} | {inertia:g} | {limit:g} | {name} | {cells} |")
    return rows


def _identify(model: PlantFields, plan: Plan) -> str:
    try:
        script = commission_offline(model, plan, BITS)
    except CommissionStop as exc:
        return f"stopped: {exc} | | | |"
    seconds = len(script.samples) * plan.dt
    if script.direction == -1:
        return f"found reversed | | | {seconds:.1f} |"
    x, u = script.record()
    try:  # as drive commission fits: the position's torques it shows, and the figures with them
        terms = find_terms(x, u, plan.dt, Q, 0, TERM_SHARE * plan.torque_limit)
    except NotIdentifiable as exc:
        return f"refused: {str(exc).split(':')[0]} | | | {seconds:.1f} | | |"
    found = terms.fit
    coulomb = model.coulomb.coulomb if model.plant == "coulomb" else model.lugre.fc
    cogging = f"{terms.cogging_torque:.3g} at {terms.cogging_periods}" if terms.cogging_periods else "-"
    gravity = f"{terms.gravity_torque:.3g}" if terms.gravity is not None else "-"
    return (
        f"right | {found.inertia / model.inertia - 1:+.2%} | {found.coulomb / coulomb - 1:+.1%} | "
        f"{seconds:.1f} | {found.load:.3g} | {gravity} | {cogging}"
    )


def profile_rows(quick: bool = False) -> list[str]:
    rows = []
    seconds = 1.0 if quick else 20.0
    for profile, node in (("builtin", 0), ("odrive", 3), ("cia402", 5))[: 1 if quick else None]:
        where = {"profile": profile, "node_id": node}
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "commissioned.yaml"
            bus = can.Bus(interface="emulator", initial_position=0.0, initial_velocity=0.0, **BLDC, **where)
            try:
                found = drive.commission(
                    bus, {"log": {"file": None}, **where}, torque_limit=0.2, window=(-3.0, 3.0), out=out,
                    log=Path(tmp) / "c.blf",
                )  # fmt: skip
            finally:
                bus.shutdown()
            if found.error:
                rows.append(f"| {profile} | {found.error} | | | | |")
                continue
            written = yaml.safe_load(out.read_text())
            rms = [_run(written, where, None, seconds), _run(written, where, 1e-4, seconds)]
        rows.append(
            f"| {profile} | {found.inertia / 1e-4 - 1:+.2%} | {found.coulomb / 0.02 - 1:+.1%} | "
            f"{found.seconds:.1f} | {rms[0]:.3g} | {rms[1]:.3g} |"
        )
    return rows


def _run(written: dict[str, Any], where: dict[str, Any], inertia: float | None, seconds: float) -> float:
    settings = {k: v for k, v in written.items() if k != "bus"}
    settings["duration_s"] = seconds
    settings["controller"] = {**settings["controller"], **({} if inertia is None else {"inertia": inertia})}
    bus = can.Bus(interface="emulator", initial_position=0.0, initial_velocity=0.0, **BLDC, **where)
    try:
        with drive.Loop(bus, settings) as loop:
            loop.run()
        return loop.summary().rms_tracking_error
    finally:
        bus.shutdown()


def stopping_rows(quick: bool = False) -> list[str]:
    rows = []
    for inertia, limit in ((1e-4, 0.2), (1.0, 10.0), (50.0, 100.0))[: 1 if quick else None]:
        friction = CoulombFriction(0.1 * inertia, 0.1 * limit, 100.0)
        for speed in (0.05, 2.0, 10.0, 40.0)[: 1 if quick else None]:
            rows.append(f"| {inertia:g} | {limit:g} | {_stop(inertia, limit, friction, speed)} |")
    return rows


def _stop(inertia: float, limit: float, friction: CoulombFriction, speed: float) -> str:
    """From a start moving at ``speed`` towards the edge at 1 rad, a little farther from it
    than the envelope's braking distance, the law asking full torque on: the speed where
    braking began, the distance predicted there and the one the axis took to stop."""
    edge = 1.0
    envelope = EnvelopeConfig(window=(-1e6, edge), count=Q)
    config = ControllerConfig(
        observer=ObserverParams(k1=3.0, vartheta=100.0),
        inertia=inertia,
        torque_limit=limit,
        initial="estimates",
        initial_estimates=ObserverState(speed, friction.viscous / inertia, friction.coulomb / inertia),
        position_quantum=Q,
        envelope=envelope,
    )
    ctrl = AdaptiveController(config, Constant(edge + 1e4))  # far beyond the edge: the law saturates
    env = ctrl.envelope
    assert env is not None
    start = edge - 1.5 * env.stopping_distance(speed, limit) - 0.01
    axis = plant_of(PlantFields(plant="coulomb", inertia=inertia, coulomb=friction))
    axis.reset(start, speed)
    began = predicted = at = math.nan
    furthest = -math.inf
    for _ in range(round(600.0 / 1e-3)):
        braking = env.braking
        try:
            u = ctrl.step(reading(axis.position, Q))
        except drive.SafetyFault as exc:
            return f"{speed:g} | stopped: {exc} | | |"
        if env.braking > braking and math.isnan(began):
            began, at = axis.position, axis.velocity
            predicted = env.stopping_distance(max(ctrl.observer.x2hat, env.measured), 0.0)
        axis.step(u, 1e-3)
        furthest = max(furthest, axis.position)
        if not math.isnan(began) and axis.velocity <= 0.0:
            break
    return f"{at:.3g} | {predicted:.4g} | {furthest - began:.4g} | {edge - furthest:.3g}"


def main(argv: list[str] | None = None) -> int:
    args = parse(argparse.ArgumentParser(description=__doc__.splitlines()[0]), argv)
    quick = args.quick  # the first row of each table, runs of 1 s
    print("### Identification, offline (window +-1 rad, 16-bit encoder, 1 kHz)\n")
    columns = ("plant", "J", "torque limit, N m", "the axis adds", "direction", "J error", "Coulomb error")
    print("| " + " | ".join(columns) + " | s | load, N m | gravity found, N m | cogging found, N m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(identification_rows(quick)))
    print("\n### `drive commission` then `drive run`, the BLDC on the in-process emulator\n")
    print("| profile | J error | Coulomb error | s | RMS tracking, written J | RMS tracking, true J |")
    print("|---|---|---|---|---|---|")
    print("\n".join(profile_rows(quick)))
    print("\n### Stopping distance (the law pushing beyond the edge, Coulomb plant)\n")
    print(
        "| J | torque limit, N m | speed at braking, rad/s | predicted, rad | stopped in, rad "
        "| left to the edge, rad |"
    )
    print("|---|---|---|---|---|---|")
    print("\n".join(stopping_rows(quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
