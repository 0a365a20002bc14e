"""The README's profile table: each example pair once, as its files say, with its figures.

    python -m scripts.example_table [--seconds 20]

Each pair of docs/examples runs as in tests/test_examples.py (the emulator serving on
127.0.0.1, ``drive run --config`` of the example joined to it), for ``--seconds`` in real
time; one markdown row each: the profile, the ticks, the tracking error over the last 20 %
of the run, the final estimates and how the run ended.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from scripts._args import parse
from scripts.examples_under_load import EXAMPLES, PAIRS, one


def row(controller: str, summary: dict[str, Any]) -> str:
    config = yaml.safe_load((EXAMPLES / controller).read_text())
    axes = summary.get("axes") or {"axis0": summary}
    figures = "; ".join(
        f"{a.get('rms_tracking_error', float('nan')):.3g} rad, "
        f"θ1 {a.get('theta1_hat', float('nan')):.3g}, θ2 {a.get('theta2_hat', float('nan')):.3g}"
        for a in axes.values()
    )
    return (
        f"| {config.get('profile', 'builtin')} | `{controller}` | {config.get('rate_hz', 1000):g} Hz, "
        f"{config.get('clock', 'drive')} | {summary.get('ticks')} | {figures} | "
        f"{summary.get('invalid_frames', 0)} | {summary.get('stop_reason')} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--pairs", type=int, help="the first N example pairs only (default: all)")
    args = parse(parser, None, seconds=0.5, pairs=2)
    print(
        "| profile | controller file | rate, clock | ticks | RMS tracking, θ1, θ2 | refused frames | stop |"
    )
    print("|---|---|---|---|---|---|---|")
    for controller, emulator in PAIRS[: args.pairs]:
        with tempfile.TemporaryDirectory() as tmp:
            summary = one(controller, emulator, args.seconds, Path(tmp), None)
        print(row(controller, summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
