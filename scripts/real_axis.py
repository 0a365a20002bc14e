"""The small BLDC of docs/examples/emulator-bldc.yaml with what a real axis adds, one at a
time: the controller of docs/examples/controller-bldc.yaml against it in lockstep through
the in-process emulator bus, 20 s each; a table of how each went.

    python -m scripts.real_axis [--duration 20]
"""

from __future__ import annotations

import argparse
import threading
from pathlib import Path
from typing import Any

import yaml

from drive.runtime.app import run_controller
from scripts._args import parse

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
CASES: dict[str, dict[str, Any]] = {
    "as given": {},
    "load 0.005 N m": {"load_torque": 0.005},
    "cogging 2 mN m, 6 a turn": {"cogging_torque": 0.002, "cogging_periods": 6},
    "torque constant 0.8x": {"torque_gain": 0.8},
    "gravity m g l 0.01 N m": {"gravity_torque": 0.01},
    "encoder reversed": {"direction": -1},
}


def run(mechanics: dict[str, Any], seconds: float) -> dict[str, Any]:
    motor = yaml.safe_load((EXAMPLES / "emulator-bldc.yaml").read_text())
    motor.pop("serve")
    motor["mechanics"] = {**motor["mechanics"], **mechanics}
    overrides = {"duration_s": seconds, "log": {"file": None}}
    bus = {"interface": "emulator", "channel": "default", **motor}
    summary = run_controller(str(EXAMPLES / "controller-bldc.yaml"), overrides, bus, threading.Event())
    return summary.as_dict()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    args = parse(parser, argv, duration=1.0)
    columns = (
        "the axis adds",
        "RMS tracking error, rad",
        "max, rad",
        "theta1_hat, 1/s",
        "theta2_hat, rad/s^2",
    )
    print("| " + " | ".join(columns) + " | ended |")
    print("|---|---|---|---|---|---|")
    for name, mechanics in CASES.items():
        s = run(mechanics, args.duration)
        ended = s["error"] or s["stop_reason"]
        print(
            f"| {name} | {s['rms_tracking_error']:.3g} | {s['max_tracking_error']:.3g} | "
            f"{s['theta1_hat']:.4g} | {s['theta2_hat']:.4g} | {ended} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
