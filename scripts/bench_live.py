"""What the decoded channels cost the tick: runs side by side, pair by pair, as users run them.

    python -m scripts.bench_live [--pairs 8] [--seconds 10] [--json docs/bench_live.json]

The emulator in real time in its own process (its loopback server), and ``drive run``
against it as a user starts it, in pairs, their order alternating:

- ``view``: ``--foxglove`` with Foxglove's own client (``@foxglove/ws-protocol`` under
  node, tests/foxglove/subscribe.mjs) subscribed to every channel for the whole run,
  against the same run without the view (``--client-nice``: the client at that niceness,
  ``--client-idle``: under SCHED_IDLE; ``view-alone``: the view with no client);
- ``mcap``: ``--log run.mcap`` (every frame and the decoded channels) against
  ``--log run.blf`` (the frames alone).

Each run's summary gives the tick's compute time and its receive-to-send time (p50, p99);
each pair gives their ratios, and the figure is the median ratio over the pairs, which
holds when the machine's speed drifts between pairs.  ``--json`` writes every run's
figures.  The client says how many messages it received, and of how many ticks.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from scripts._args import parse

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drive.demo import Emulator  # noqa: E402

CLIENT = ROOT / "tests" / "foxglove" / "subscribe.mjs"
STATED = ("--set", "controller.inertia=1.0", "--set", "controller.torque_limit=100.0")
FIGURES = ("tick_compute_p50_us", "tick_compute_p99_us", "rx_to_tx_p50_us", "rx_to_tx_p99_us")


BOTH: list[str] = []  # on both runs' command lines: --fifo
CLIENT_NICE: int | None = None  # --client-nice
CLIENT_IDLE = False  # --client-idle


def _yielding() -> None:
    """In the client's process before it starts: the niceness or policy asked for."""
    if CLIENT_NICE is not None:
        os.nice(CLIENT_NICE)
    if CLIENT_IDLE:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def one(url: str, seconds: float, extra: list[str], work: Path, client: bool) -> dict[str, Any]:
    """One ``drive run``; its summary's figures, and what the live client heard."""
    command = [
        sys.executable,
        "-m",
        "drive",
        "run",
        "-i",
        "socketcand",
        "-c",
        url,
        "--duration",
        str(seconds),
    ]
    proc = subprocess.Popen(
        [*command, "--json", *STATED, *BOTH, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=work,
    )
    heard = None
    if client:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # "drive: foxglove: serving ws://..."
        if "serving" not in line:
            proc.kill()
            raise SystemExit(f"bench_live: the run did not serve: {line.strip()}")
        listener = subprocess.run(
            ["node", str(CLIENT), line.split()[-1], str(seconds + 1)],
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_yielding,
        )
        body = json.loads(listener.stdout)
        loop = body["topics"].get("/loop", {})
        heard = {
            "messages": sum(t["count"] for t in body["topics"].values()),
            "loop_messages": loop.get("count", 0),
            "ticks_spanned": (loop["last"]["tick"] - loop["first"]["tick"] + 1) if loop.get("first") else 0,
        }
    out, _ = proc.communicate(timeout=120)
    summary = json.loads(out.strip().splitlines()[-1])
    if summary["error"] is not None:
        raise SystemExit(f"bench_live: a run failed: {summary['error']}")
    return {
        **{k: summary[k] for k in FIGURES},
        "ticks": summary["ticks"],
        "overruns": summary["overruns"],
        "heard": heard,
    }


def compare(url: str, name: str, pairs: int, seconds: float, work: Path) -> dict[str, Any]:
    runs: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for i in range(pairs):
        if name in ("view", "view-alone"):  # the view, with Foxglove's client subscribed or none
            variants = [([], False), (["--foxglove", "127.0.0.1:0"], name == "view")]
        else:
            variants = [(["--log", str(work / "run.blf")], False), (["--log", str(work / "run.mcap")], False)]
        order = [0, 1] if i % 2 == 0 else [1, 0]
        got: dict[int, dict[str, Any]] = {}
        for k in order:
            got[k] = one(url, seconds, variants[k][0], work, variants[k][1])
        runs.append((got[0], got[1]))
        base, new = got[0], got[1]
        ratios = "  ".join(f"{f.replace('_us', '')} {new[f] / base[f]:.3f}" for f in FIGURES)
        print(
            f"{name} pair {i + 1}: {ratios}" + (f"  heard {new['heard']}" if new["heard"] else ""), flush=True
        )
    medians = {f: statistics.median(b[f] / max(a[f], 1e-9) for a, b in runs) for f in FIGURES}
    said = "  ".join(f"{f.replace('_us', '')} {v:.3f}" for f, v in medians.items())
    print(f"{name}: median ratio over {pairs} pairs (with / without): {said}", flush=True)
    return {"median_ratio": medians, "pairs": [{"without": a, "with": b} for a, b in runs]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=10.0, help="each run's length")
    parser.add_argument(
        "--only", choices=["view", "view-alone", "mcap"], help="one comparison (default all three)"
    )
    parser.add_argument(
        "--client-nice", type=int, help="run the client at this niceness (a viewer that yields the CPU)"
    )
    parser.add_argument(
        "--client-idle",
        action="store_true",
        help="run the client under SCHED_IDLE: a viewer that takes only CPU nothing else wants",
    )
    parser.add_argument("--json", type=Path, help="write every run's figures here")
    parser.add_argument(
        "--fifo",
        type=int,
        help="both runs, and the emulated drive, under SCHED_FIFO at this priority (realtime.fifo_priority)",
    )
    args = parse(parser, argv, pairs=1, seconds=1.0)
    if args.fifo is not None:
        BOTH[:] = ["--set", f"realtime.fifo_priority={args.fifo}"]
    global CLIENT_NICE, CLIENT_IDLE
    CLIENT_NICE, CLIENT_IDLE = args.client_nice, args.client_idle
    if shutil.which("node") is None or not (CLIENT.parent / "node_modules").is_dir():
        print("bench_live: needs node and tests/foxglove/node_modules (npm ci there)", file=sys.stderr)
        return 1
    out: dict[str, Any] = {"command": " ".join(["python -m scripts.bench_live", *(argv or sys.argv[1:])])}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        served = {"host": "127.0.0.1", "port": 0}
        emulated: dict[str, Any] = {"serve": served, "mode": "realtime", "plant": "lugre"}
        if args.fifo is not None:  # the drive too: a device of its own, which no viewer takes time from
            emulated["realtime"] = {"fifo_priority": args.fifo}
        (work / "emulator.yaml").write_text(yaml.safe_dump(emulated))
        emulator = Emulator(work / "emulator.yaml", work / "emulator.log")
        try:
            url = emulator.wait_for("emulator: serving", timeout=60.0)
            for name in [args.only] if args.only else ["view", "view-alone", "mcap"]:
                out[name] = compare(url, name, args.pairs, args.seconds, work)
                time.sleep(0.1)
        finally:
            emulator.stop()
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
