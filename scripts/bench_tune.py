"""The replay of a tuning grid: one candidate after another against one vectorised pass.

    python scripts/bench_tune.py [--seconds 60] [--repeat 3]

Makes a lockstep run of ``--seconds`` on the emulated drive in this process (LuGre,
chirp, k1 = 7; its log and run record in a temporary folder), then replays the 100
candidates of a 10 x 10 grid (k1 from 1 to 30, vartheta from 20 to 300) both ways,
``--repeat`` times each, alternating: the old path (``replay`` per candidate, as
``drive tune`` did) and ``replay_many`` (the grid side by side in numpy arrays, as it
does now).  Prints the wall times of each (min and median), their ratio, and the
largest relative difference between the two on the candidates' final estimates and
horizon residuals.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

import drive  # noqa: E402
from drive.tuning.replay import ReplayResult, replay, replay_many  # noqa: E402
from drive.tuning.tune import online_settings, replay_setup  # noqa: E402

K1S = [float(k) for k in np.geomspace(1.0, 30.0, 10)]
VARTHETAS = [float(v) for v in np.geomspace(20.0, 300.0, 10)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "traffic.blf"
        bus = can.Bus(interface="emulator", plant="lugre")
        try:
            settings = {"controller": {"k1": 7.0}, "reference": {"type": "chirp"}, "feedback_wait_s": 5.0}
            with drive.Loop(bus, settings, log=log) as loop:
                loop.run(seconds=args.seconds)
        finally:
            bus.shutdown()
        online = online_settings(log, None)
        run = online.read()
        _, spec = online.axis(None)
        setup = replay_setup(online.settings, spec)
    grid = [(k, v) for k in K1S for v in VARTHETAS]
    times: dict[str, list[float]] = {"one at a time": [], "one pass": []}
    alone: list[ReplayResult] = []
    together: list[ReplayResult] = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        alone = [replay(run, setup, k, v) for k, v in grid]
        times["one at a time"].append(time.perf_counter() - t)
        t = time.perf_counter()
        together = replay_many(run, setup, grid)
        times["one pass"].append(time.perf_counter() - t)
    print(f"{run.samples} samples ({args.seconds:g} s log), {len(grid)} candidates, {args.repeat} runs each")
    for name, ts in times.items():
        print(f"  {name:14} min {min(ts):6.2f} s  median {statistics.median(ts):6.2f} s")
    ratio = statistics.median(times["one at a time"]) / statistics.median(times["one pass"])
    print(f"  one pass is {ratio:.1f}x faster (medians)")
    # drive tune makes one pass in a fresh process: its arrays' memory touched the first time
    print(f"  the first pass of this process (as drive tune runs it): {times['one pass'][0]:.2f} s")
    worst = 0.0
    for a, b in zip(together, alone, strict=True):
        for x, y in ((a.theta1[-1], b.theta1[-1]), (a.theta2[-1], b.theta2[-1])):
            if np.isfinite(y):
                worst = max(worst, abs(x - y) / max(abs(y), 1e-9))
        if np.isfinite(b.horizon_rms_counts):
            worst = max(worst, abs(a.horizon_rms_counts - b.horizon_rms_counts) / b.horizon_rms_counts)
    print(f"  largest relative difference, final estimates and horizon residuals: {worst:.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
