"""``drive tune`` of a 10 x 10 grid on a 60 s log: the whole command, and its parts by path.

    python -m scripts.bench_tune [--seconds 60] [--repeat 3] [--alone]

Makes a lockstep run of ``--seconds`` on the emulated drive in this process (LuGre,
chirp, k1 = 7; its log and run record in a temporary folder), then times, ``--repeat``
times each and alternating:

- the whole command as a user runs it, ``python -m drive tune LOG --k1 ... --vartheta ...
  --json`` in a fresh process (imports, reading the log, the replay, the scores);
- reading the log (``read_log``);
- the replay of the 100 candidates (k1 from 1 to 30, vartheta from 20 to 300) in one
  pass, by each engine this build has: ``kernel``, the C loops of the wheel, and ``numpy``,
  the candidates side by side in numpy arrays (the editable install's; the path before
  the kernel); with ``--alone``, also ``replay`` per candidate (the path before them both:
  about 20 s).

Prints the wall times of each (min and median), the engines' ratio to numpy's, and the
largest relative difference between the engines on the candidates' final estimates and
horizon residuals.  The build is this interpreter's: run it in the tree for the pure
one, in ``scripts/compiled_tree.py``'s copy for the wheel's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from scripts._args import parse

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

import drive  # noqa: E402
from drive.base.version import build_name  # noqa: E402
from drive.tuning.replay import KERNEL_BUILT, ReplayResult, replay, replay_many  # noqa: E402
from drive.tuning.traffic import read_log  # noqa: E402
from drive.tuning.tune import online_settings, replay_setup  # noqa: E402

K1S = [float(f"{k:.3g}") for k in np.geomspace(1.0, 30.0, 10)]
VARTHETAS = [float(f"{v:.3g}") for v in np.geomspace(20.0, 300.0, 10)]


def make_log(folder: Path, seconds: float) -> Path:
    log = folder / "traffic.blf"
    bus = can.Bus(interface="emulator", plant="lugre")
    try:
        settings = {"controller": {"k1": 7.0}, "reference": {"type": "chirp"}, "feedback_wait_s": 5.0}
        with drive.Loop(bus, settings, log=log) as loop:
            loop.run(seconds=seconds)
    finally:
        bus.shutdown()
    return log


def whole_command(log: Path) -> Callable[[], object]:
    grid = ["--k1", *map(str, K1S), "--vartheta", *map(str, VARTHETAS), "--json"]
    command = [sys.executable, "-m", "drive", "tune", str(log), *grid]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return lambda: subprocess.run(command, env=env, capture_output=True, check=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--alone", action="store_true", help="also replay each candidate alone (slow)")
    args = parse(parser, argv, seconds=2.0, repeat=1)
    grid = [(k, v) for k in K1S for v in VARTHETAS]
    engines = ["kernel", "numpy"] if KERNEL_BUILT else ["numpy"]
    with tempfile.TemporaryDirectory() as tmp:
        log = make_log(Path(tmp), args.seconds)
        online = online_settings(log, None)
        run = online.read()
        _, spec = online.axis(None)
        setup = replay_setup(online.settings, spec)
        steps: dict[str, Callable[[], object]] = {
            "drive tune (whole)": whole_command(log),
            "read_log": lambda: read_log(log, online.settings),
        }
        results: dict[str, list[ReplayResult]] = {}
        for engine in engines:
            steps[f"replay: {engine}"] = lambda e=engine: results.__setitem__(
                e, replay_many(run, setup, grid, engine=e)
            )
        if args.alone:
            steps["replay: one at a time"] = lambda: [replay(run, setup, k, v) for k, v in grid]
        times: dict[str, list[float]] = {name: [] for name in steps}
        for _ in range(args.repeat):
            for name, step in steps.items():
                t = time.perf_counter()
                step()
                times[name].append(time.perf_counter() - t)
    print(
        f"{build_name()} build; {run.samples} samples ({args.seconds:g} s log, {run.frames} frames), "
        f"{len(grid)} candidates, {args.repeat} runs each"
    )
    for name, ts in times.items():
        print(f"  {name:22} min {min(ts):6.2f} s  median {statistics.median(ts):6.2f} s")
    base = statistics.median(times["replay: numpy"])
    for name in times:
        if name.startswith("replay: ") and name != "replay: numpy":
            print(
                f"  {name[8:]} against numpy: {base / statistics.median(times[name]):.1f}x faster (medians)"
            )
    if "kernel" in results:
        worst = 0.0
        for a, b in zip(results["kernel"], results["numpy"], strict=True):
            for x, y in ((a.theta1[-1], b.theta1[-1]), (a.theta2[-1], b.theta2[-1])):
                if np.isfinite(y):
                    worst = max(worst, abs(x - y) / max(abs(y), 1e-9))
            if np.isfinite(b.horizon_rms_counts):
                worst = max(worst, abs(a.horizon_rms_counts - b.horizon_rms_counts) / b.horizon_rms_counts)
        print(f"  kernel against numpy, final estimates and horizon residuals: at most {worst:.1e} apart")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
