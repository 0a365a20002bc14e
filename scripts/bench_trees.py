"""Speed of this tree against another checkout of the project, pair by pair.

    git worktree add /tmp/base <commit>
    python -m scripts.bench_trees /tmp/base [--pairs 3]

Each pair runs the same measurement in the other tree, then in this one, each in a fresh
process: the offline closed loop of every plant (``emulator simulate``'s loop, 30 s of the
paper's chirp, the median of three), the tick alone against the instant bus and the
lockstep through the in-process emulator bus (``scripts/bench_loop.py``'s, 5 s each).
It prints each pair and its ratio; the machine's drift moves both sides of a pair alike.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from scripts._args import parse

HERE = Path(__file__).resolve().parents[1]

MEASURE = """
import argparse, json, statistics
from emulator.cli import add_scenario_arguments, scenario_from_args
from emulator.offline.simulate import simulate
import scripts.bench_loop as bl
p = argparse.ArgumentParser()
add_scenario_arguments(p)
out = {}
for plant in ("coulomb", "lugre", "hydraulic"):
    sc = scenario_from_args(p.parse_args(["--plant", plant, "--duration", "30"]))
    wall = statistics.median(simulate(sc).wall_time_s for _ in range(3))
    out[f"offline {plant}, x real time"] = 30.0 / wall
tick = bl.instant(5.0)
out["tick p50, us"] = tick["tick_compute_p50_us"]
out["tick p99, us"] = tick["tick_compute_p99_us"]
out["lockstep, emulator bus, x real time"] = bl.emulator_bus(5.0)["realtime_factor"]
print(json.dumps(out))
"""


def measure(tree: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run(
        [sys.executable, "-c", MEASURE], cwd=tree, env=env, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise SystemExit(f"bench_trees: {tree}: {proc.stderr.strip().splitlines()[-1]}")
    figures: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return figures


def commit(tree: Path) -> str:
    """The checkout's commit, and whether its files differ from it."""
    git = ["git", "-C", str(tree)]
    head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=False)
    dirty = subprocess.run(
        [*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
    )
    if head.returncode != 0:
        return f"{tree} (not a git checkout)"
    return head.stdout.strip() + (" with local changes" if dirty.stdout.strip() else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("other", type=Path, help="the other checkout (the baseline)")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--json", help="write the pairs to this file")
    args = parse(parser, argv, pairs=1)
    pairs = [(measure(args.other), measure(HERE)) for _ in range(args.pairs)]
    print(f"{'':38} {'other':>9} {'this':>9} {'this / other':>13}")
    for key in pairs[0][0]:
        for old, new in pairs:
            print(f"{key:38} {old[key]:9.1f} {new[key]:9.1f} {new[key] / old[key]:13.2f}")
        ratios = [new[key] / old[key] for old, new in pairs]
        print(f"{key + ', median ratio':38} {'':9} {'':9} {statistics.median(ratios):13.2f}")
    if args.json:
        record = {"other": commit(args.other), "this": commit(HERE), "pairs": pairs}
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
