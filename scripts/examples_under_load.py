"""Each example pair, run after run, while CPU hogs compete for the cores.

    python -m scripts.examples_under_load [--runs 10] [--seconds 5] [--hogs 2]

For every example under docs/examples with an emulator beside it: the emulator serving on
127.0.0.1 (a port of its own), ``drive run --config`` of the example joined to it, for
``--seconds``; ``--hogs`` busy processes spin the whole time.  Each stop that is not
"duration reached" is printed with its reason: a false alarm is a stop that blames the
drive or another sender while both did as they should.  Exit 1 if any run stopped early.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import yaml

from drive.demo import Emulator
from scripts._args import parse

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
PAIRS = [
    ("controller-socketcand.yaml", "emulator.yaml"),
    ("controller-odrive.yaml", "emulator-odrive.yaml"),
    ("controller-odrive-0.6.yaml", "emulator-odrive-0.6.yaml"),
    ("controller-cia402-two-axes.yaml", "emulator-cia402-two-axes.yaml"),
    ("controller-bldc.yaml", "emulator-bldc.yaml"),
    ("controller-mit.yaml", "emulator-mit.yaml"),
    ("controller-moteus.yaml", "emulator-moteus.yaml"),
]


def _spin() -> None:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    while True:
        pass


def one(controller: str, emulator: str, seconds: float, work: Path, fifo: int | None) -> dict[str, object]:
    chrt = ["chrt", "-f", str(fifo)] if fifo else []
    config = yaml.safe_load((EXAMPLES / emulator).read_text())
    config["serve"]["port"] = 0
    path = work / emulator
    path.write_text(yaml.safe_dump(config))
    argv = [*chrt, sys.executable, "-m", "emulator", "run", "--config", str(path), "--exit-with-parent"]
    emu = Emulator(path, work / "emulator.log", argv)
    try:
        url = emu.wait_for("emulator: serving", timeout=60.0)
        run = [*chrt, sys.executable, "-m", "drive", "run", "--config", str(EXAMPLES / controller)]
        interface = "remote" if url.startswith("ws://") else "socketcand"  # a CAN FD bus: python-can-remote's
        proc = subprocess.run(
            [*run, "-i", interface, "-c", url, "--duration", str(seconds), "--json"],
            capture_output=True,
            text=True,
            timeout=120 + 4 * seconds,
            cwd=work,
        )
    finally:
        emu.stop()
    lines = proc.stdout.strip().splitlines()
    if not lines:
        return {"stop_reason": proc.stderr.strip().splitlines()[-1], "ticks": 0}
    summary: dict[str, object] = json.loads(lines[-1])
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--fifo", type=int, help="run both programs under chrt -f PRIORITY")
    parser.add_argument("--pairs", type=int, help="the first N example pairs only (default: all)")
    args = parse(parser, None, runs=1, seconds=0.5, hogs=1, pairs=2)
    hogs = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.hogs)]
    for hog in hogs:
        hog.start()
    early = 0
    try:
        for controller, emulator in PAIRS[: args.pairs]:
            reasons: Counter[str] = Counter()
            overruns = []
            for k in range(args.runs):
                with tempfile.TemporaryDirectory() as tmp:
                    summary = one(controller, emulator, args.seconds, Path(tmp), args.fifo)
                reason = str(summary["stop_reason"])
                reasons[reason] += 1
                overruns.append(summary.get("overruns", 0))
                if reason != "duration reached":
                    early += 1
                    print(f"  {controller} run {k + 1}: {reason}", flush=True)
            ok = reasons.pop("duration reached", 0)
            print(
                f"{controller:34} {ok}/{args.runs} to the end, overruns per run max "
                f"{max(overruns)}" + (f"; early: {dict(reasons)}" if reasons else ""),
                flush=True,
            )
    finally:
        for hog in hogs:
            hog.terminate()
    return 1 if early else 0


if __name__ == "__main__":
    sys.exit(main())
