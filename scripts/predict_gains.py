"""How well ``drive tune --alpha1 .. --alpha2 ..`` predicts tracking gains it never ran.

    python -m scripts.predict_gains [--plant coulomb] [--seconds 100]

A lockstep run through the in-process emulator bus with the default tracking gains
(alpha1 = alpha2 = 100, k1 = 7, the paper's chirp), logged; ``drive tune`` of that log
with a grid of tracking gains; then a run of each pair of the grid on the same emulated
drive.  Prints, for each pair, the tracking error predicted on the identified plant, the
one the run with those gains measured, and their ratio, and what ``drive tune``
recommended.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drive.runtime.app import run_controller
from drive.tuning.tune import tune
from scripts._args import parse

ALPHA1 = [100.0, 400.0]
ALPHA2 = [20.0, 100.0]


def run(
    folder: Path,
    plant: str,
    seconds: float,
    alpha1: float = 100.0,
    alpha2: float = 100.0,
    truth: bool = False,
) -> tuple[Path, float]:
    """A logged lockstep run (k1 = 7) through the in-process emulator bus, its settings
    beside the log (``truth``: with the emulator's truth frames); its log and its RMS
    tracking error."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "emulator.yaml").write_text(yaml.safe_dump({"plant": plant, "truth": truth}))
    log = folder / "traffic.blf"
    settings = {
        "duration_s": seconds,
        "controller": {"k1": 7.0, "alpha1": alpha1, "alpha2": alpha2},
        "log": {"file": str(log)},
    }
    (folder / "controller.yaml").write_text(yaml.safe_dump(settings))
    bus = {"interface": "emulator", "channel": str(folder / "emulator.yaml")}
    summary = run_controller(str(folder / "controller.yaml"), {}, bus, threading.Event())
    if summary.error is not None:
        raise SystemExit(f"predict_gains: the run stopped: {summary.error}")
    return log, summary.rms_tracking_error


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", choices=("coulomb", "lugre"), default="coulomb")
    parser.add_argument("--seconds", type=float, default=100.0)
    args = parse(parser, argv, seconds=2.0)
    with tempfile.TemporaryDirectory() as tmp:
        log, measured = run(Path(tmp) / "online", args.plant, args.seconds, 100.0, 100.0)
        report = tune(log, None, None, [7.0], None, progress=False, alpha1s=ALPHA1, alpha2s=ALPHA2)
        tracking = report["tracking"]
        m = tracking["model"]
        print(
            f"{args.plant}, {args.seconds:g} s: identified th1 = {m['theta1']:.4f}, th2 = {m['theta2']:.4f}, "
            f"start speed {m['start_speed']:.4f} rad/s"
        )
        print(f"{'alpha1':>8} {'alpha2':>8} {'predicted':>11} {'ran':>11} {'ratio':>7}")
        for c in tracking["candidates"]:
            a1, a2 = c["alpha1"], c["alpha2"]
            ran = (
                measured
                if c["online"]
                else run(Path(tmp) / f"{a1:g}-{a2:g}", args.plant, args.seconds, a1, a2)[1]
            )
            mark = " (the run's own)" if c["online"] else ""
            predicted = c["rms_tracking_error"]
            print(f"{a1:8g} {a2:8g} {predicted:11.4e} {ran:11.4e} {predicted / ran:7.3f}{mark}")
        best = tracking["recommended"]
        pick = "" if best is None else f"alpha1 = {best['alpha1']:g}, alpha2 = {best['alpha2']:g}: "
        print(f"recommended: {pick}{tracking['why']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
