"""An ODrive in real time with a share of its Get_Encoder_Estimates dropped.

    python -m scripts.odrive_drops [--seconds 15] [--drop 0.02] [--plant coulomb|lugre]

Three runs of docs/examples/controller-odrive-0.6.yaml against the emulated ODrive of
docs/examples/emulator-odrive-0.6.yaml (its own process, on its loopback server), the
same seeded plant each time, the paper's J = 1 in place of the example's motor.  The
default plant is the paper's Coulomb model, whose
friction parameters are constants the estimates converge to (viscous 0.4, Coulomb 1.0
per unit inertia; the controller's inertia, gain and reference set for it); ``lugre`` is
the paper's LuGre, whose effective parameters move with the motion:

- loss-free;
- with ``--drop`` of the positions dropped (seeded), each position placed by the stream's
  cadence (the default for a drive on the wall clock);
- the same drops, each position counted one sample (what the loop did before: set here
  by declaring a lockstep peer, ``feedback_wait_s``).

It prints each run's final estimates against the loss-free run's, the drive samples the
loop counted as lost against the frames the emulator dropped, and the replay of each
log with the run's own gains against its final estimates (``drive tune``'s online
candidate).  Exit 1 if the cadence run is more than 2 % off or its replay is not exact.
A run this host stalls for the feedback timeout (50 ms: it happens on a shared machine)
is run again, at most twice, and said so.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import yaml

from scripts._args import parse

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drive.demo import Emulator  # noqa: E402
from drive.runtime.app import run_controller  # noqa: E402
from drive.tuning.tune import tune  # noqa: E402

EXAMPLES = ROOT / "docs" / "examples"


def one_run(
    folder: Path, name: str, seconds: float, drop: float, counted: bool, plant: str = "lugre"
) -> dict[str, Any]:
    """A run of the example pair; its summary and the tune report's online candidate."""
    emulator = yaml.safe_load((EXAMPLES / "emulator-odrive-0.6.yaml").read_text())
    # the paper's J = 1 plant with its own friction, not the example's small motor: the
    # estimates are compared with constants, under the paper's gains
    emulator["plant"] = plant
    emulator["inertia"] = 1.0
    emulator.pop("coulomb", None)
    paper = {"bandwidth": None, "initial_theta1": 0.0, "initial_theta2": 0.0}
    controller: dict[str, Any] = {"controller": {**paper, "k1": 7.0, "inertia": 0.0005, "torque_limit": 1.0}}
    if plant == "coulomb":  # the paper's model: its parameters are constants to converge to
        emulator["torque_limit"] = 10.0
        controller = {
            "controller": {**paper, "k1": 20.0, "inertia": 1.0, "torque_limit": 10.0},
            "reference": {"type": "sine", "params": {"amplitude": 0.2, "frequency": 1.0}},
        }
    else:  # as the example ran before it played a small motor
        controller["reference"] = {"type": "sine", "params": {"amplitude": 1.0, "frequency": 0.2}}
    emulator["bus"] = {"interface": "virtual", "channel": f"drops-{name}-{folder.name}"}
    emulator["serve"] = {"host": "127.0.0.1", "port": 0}
    emulator["duration_s"] = seconds + 30.0
    if drop:
        emulator["faults"] = {"seed": 7, "drop_rate": drop, "start_s": 0.5}
    config = folder / f"{name}-emulator.yaml"
    config.write_text(yaml.safe_dump(emulator))
    emu = Emulator(config, folder / f"{name}-emulator.log")
    try:
        url = emu.wait_for("emulator: serving", timeout=30.0)
        overrides: dict[str, Any] = {
            "duration_s": seconds,
            "log": {"file": str(folder / f"{name}.blf")},
            **({"feedback_wait_s": 0.05} if counted else {}),  # the old rule: one sample a position
            **controller,
        }
        summary = run_controller(
            str(EXAMPLES / "controller-odrive-0.6.yaml"),
            overrides,
            {"interface": "socketcand", "channel": url},
            threading.Event(),
        )
    finally:
        emu.stop()
    report = tune(folder / f"{name}.blf", None, None, None, None, progress=False)
    online = next(c for c in report["candidates"] if c["online"])
    return {"summary": summary.as_dict(), "online": online}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--drop", type=float, default=0.02, help="share of positions dropped")
    parser.add_argument("--plant", default="coulomb", choices=("coulomb", "lugre"))
    args = parse(parser, argv, seconds=1.0)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cases = {"loss-free": (0.0, False), "cadence": (args.drop, False), "counted": (args.drop, True)}
        runs = {}
        for name, (drop, counted) in cases.items():
            for attempt in range(1, 4):
                run = one_run(folder, f"{name}-{attempt}", args.seconds, drop, counted, args.plant)
                error = run["summary"]["error"] or ""
                if not error.startswith("no valid encoder feedback for"):
                    break
                print(f"  {name}: attempt {attempt} ended by a stall of this host: {error}")
            runs[name] = run
    base = runs["loss-free"]["summary"]
    worst_cadence = 0.0
    print(
        f"ODrive 0.6, real time, {args.plant} plant, {args.seconds:g} s, {100 * args.drop:g} % of the "
        "positions dropped" + (" (true: theta1 0.4, theta2 1.0)" if args.plant == "coulomb" else "")
    )
    for name, run in runs.items():
        s, online = run["summary"], run["online"]
        off = max(abs(s[k] - base[k]) / abs(base[k]) for k in ("theta1_hat", "theta2_hat"))
        if name == "cadence":
            worst_cadence = off
        print(
            f"  {name:9} theta1_hat {s['theta1_hat']:.5f}  theta2_hat {s['theta2_hat']:.5f}  "
            f"({100 * off:.2f} % from loss-free)  samples lost {s['samples_lost']:>4}  "
            f"stop: {s['stop_reason']}  replay vs run: {online['final_max_rel_error']:.1e}"
        )
    exact = all(r["online"]["final_max_rel_error"] == 0.0 for r in runs.values())
    ok = worst_cadence <= 0.02 and exact
    print("within 2 % and replayed exactly" if ok else "NOT within 2 % or not replayed exactly")
    if args.quick:  # estimates a second into a run are not yet where the 2 % is judged
        print("(--quick: a smoke test; the 2 % is judged on runs of 15 s)")
        return 0 if exact else 1
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
