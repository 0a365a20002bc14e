"""The tick with the position terms against the paper's path, pair by pair.

    python -m scripts.bench_terms_tick [--pairs 7] [--seconds 5]

Each pair runs the tick alone against a bus that answers each command at once
(``scripts/bench_loop.py``'s instant drive), first with the default settings (the paper's
law), then with ``controller.bandwidth`` and five terms (a load, gravity, one cogging
harmonic); it prints both ticks' compute p50 and p99 and the median of the pairs' ratios.
Run it in a ``scripts/compiled_tree.py`` copy for the wheel's build.
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

from drive.core.controller import AdaptiveController
from drive.protocol.codec import Codec
from drive.protocol.profiles.builtin import BuiltinProfile
from drive.runtime.app import run_loop
from drive.runtime.axis import Axis
from drive.runtime.run import Run, make_loop
from drive.settings.controller import load_settings
from scripts._args import parse
from scripts.bench_loop import InstantDrive, timed

TERMS = {"bandwidth": 80.0, "k1": 80.0, "terms": {"load": True, "gravity": True, "cogging_periods": 14}}


def tick(seconds: float, controller: dict[str, Any]) -> tuple[float, float]:
    """The tick's compute p50 and p99, us, over ``seconds`` of drive time."""
    codec = Codec()
    settings = load_settings(None, {"duration_s": seconds, "controller": controller})
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    bus = InstantDrive(codec)
    try:
        axes = [Axis(BuiltinProfile(codec, 16), ctrl)]
        summary, _ = timed(lambda: run_loop(Run(settings, make_loop(settings, bus, axes, codec.telemetry))))
    finally:
        bus.shutdown()
    return summary["tick_compute_p50_us"], summary["tick_compute_p99_us"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=7)
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parse(parser, argv, pairs=1, seconds=0.5)
    p50, p99 = [], []
    for i in range(args.pairs):
        paper, terms = tick(args.seconds, {}), tick(args.seconds, TERMS)
        p50.append(terms[0] / paper[0])
        p99.append(terms[1] / paper[1])
        print(
            f"pair {i}: paper p50 {paper[0]:.2f} us, p99 {paper[1]:.2f} us; "
            f"terms p50 {terms[0]:.2f} us, p99 {terms[1]:.2f} us",
            flush=True,
        )
    print(
        f"terms over paper, median of {args.pairs} pairs: p50 {statistics.median(p50):.3f}, "
        f"p99 {statistics.median(p99):.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
