"""Real-time factor of the offline closed loop, and where the time per tick goes.

    python -m scripts.bench_offline [--repeats N] [--duration S] [--json]

Each repeat runs, side by side, the whole loop (LuGre plant, paper's chirp, 1 kHz) and its
parts on the same data: the controller tick alone (fed the recorded positions) and the
LuGre step alone (fed the recorded torques).  It prints medians and spreads over the
repeats: on a shared machine single timings are noise, ratios and medians are not.  A
fixed pure-Python workload (one small function call with a tanh per tick, the same count)
runs beside each repeat as the yardstick: ``loop / calibration`` moves far less than
seconds do when the machine is loaded.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

from drive.calibration import calibration
from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.reference import Chirp
from emulator.offline.simulate import Scenario, simulate
from emulator.plants import LuGrePlant
from scripts._args import parse


def bench(duration: float, repeats: int) -> dict[str, Any]:
    scenario = Scenario(plant="lugre", duration=duration)
    coulomb = Scenario(plant="coulomb", duration=duration)
    dt = scenario.controller.dt
    loops: list[float] = []
    loops_coulomb: list[float] = []
    ctrl_only: list[float] = []
    plant_only: list[float] = []
    calib: list[float] = []
    ratios: list[float] = []
    for _ in range(repeats):
        calib.append(calibration(scenario.ticks))
        result = simulate(scenario)
        loops.append(result.wall_time_s)
        ratios.append(result.wall_time_s / calib[-1])
        loops_coulomb.append(simulate(coulomb).wall_time_s)
        positions = result.series["y"].tolist()
        torques = result.series["torque"].tolist()
        ctrl = AdaptiveController(ControllerConfig(), Chirp())
        start = time.perf_counter()
        for y in positions:
            ctrl.step(y)
        ctrl_only.append(time.perf_counter() - start)
        plant = LuGrePlant()
        plant.reset(0.1, 0.5)
        start = time.perf_counter()
        for u in torques:
            plant.step(u, dt)
        plant_only.append(time.perf_counter() - start)
    ticks = scenario.ticks

    def stats(samples: list[float]) -> dict[str, float]:
        return {
            "median_s": statistics.median(samples),
            "min_s": min(samples),
            "max_s": max(samples),
            "us_per_tick": 1e6 * statistics.median(samples) / ticks,
        }

    return {
        "command": "python -m scripts.bench_offline " + " ".join(sys.argv[1:]),
        "python": sys.version.split()[0],
        "simulated_s": duration,
        "ticks": ticks,
        "repeats": repeats,
        "loop_lugre": stats(loops),
        "loop_coulomb": stats(loops_coulomb),
        "controller_tick": stats(ctrl_only),
        "lugre_step": stats(plant_only),
        "calibration": stats(calib),
        "loop_over_calibration_median": statistics.median(ratios),
        "realtime_factor_lugre_median": duration / statistics.median(loops),
        "realtime_factor_lugre_worst": duration / max(loops),
        "lugre_over_coulomb_loop": statistics.median(loops) / statistics.median(loops_coulomb),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--json", action="store_true")
    args = parse(parser, argv, repeats=1, duration=2.0)
    r = bench(args.duration, args.repeats)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(
        f"{r['ticks']} ticks ({r['simulated_s']:g} s at 1 kHz), {r['repeats']} repeats, Python {r['python']}"
    )
    for key in ("loop_lugre", "loop_coulomb", "controller_tick", "lugre_step", "calibration"):
        s = r[key]
        print(
            f"  {key:16} median {s['median_s']:.3f} s  [{s['min_s']:.3f} .. {s['max_s']:.3f}]"
            f"  {s['us_per_tick']:.2f} us/tick"
        )
    print(
        f"  real-time factor, LuGre loop: median {r['realtime_factor_lugre_median']:.0f}x, "
        f"worst {r['realtime_factor_lugre_worst']:.0f}x (goal >= 100x)"
    )
    print(f"  LuGre loop / Coulomb loop: {r['lugre_over_coulomb_loop']:.2f}")
    print(f"  LuGre loop / calibration workload: {r['loop_over_calibration_median']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
