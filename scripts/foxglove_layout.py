"""The Foxglove layout of docs/: the plots this project's users look at, built with the SDK.

    python -m scripts.foxglove_layout [--axis axis0 ...] [--out docs/foxglove-layout.json]
    python -m scripts.foxglove_layout --check

Four tabs over the decoded channels (docs/foxglove.md): tracking (reference and position,
the error), torque (command and the drive's applied torque), the observer's estimates
(speed, viscous and Coulomb friction) and timing (the tick's compute and receive-to-send
time, its lateness), with the drive's state beside and the raw frames of ``/can``.  Made by
``foxglove.layouts`` (foxglove-sdk), so it is the layout format the SDK itself writes;
Foxglove opens it with "Import layout from file".  ``--check``: the committed file is what
this script makes (tests/test_foxglove.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scripts._args import parse

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "foxglove-layout.json"


def layout(axes: list[str]) -> str:
    import foxglove.layouts as fl

    def plot(title: str, *paths: tuple[str, str]) -> fl.PlotPanel:
        series = [fl.PlotSeries(value=p, label=label, timestamp_method="receiveTime") for p, label in paths]
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True))

    def split(direction: str, *panels: fl.BasePanel) -> fl.SplitContainer:
        return fl.SplitContainer(direction=direction, items=[fl.SplitItem(content=p) for p in panels])  # type: ignore[arg-type]

    def each(field: str, label: str) -> list[tuple[str, str]]:
        return [(f"/axis/{a}.{field}", f"{a} {label}") for a in axes]

    states = fl.StateTransitionsPanel(
        title="drive state",
        config=fl.StateTransitionsConfig(
            paths=[fl.StateTransitionsSeries(value=f"/axis/{a}/state.state", label=a) for a in axes]
        ),
    )
    tabs = [
        ("tracking", split(
            "column",
            plot("reference and position, rad", *each("reference", "r"), *each("position", "y")),
            plot("tracking error r - y, rad", *each("error", "error")),
            states,
        )),
        ("torque", split(
            "column",
            plot("command and applied torque, N m", *each("command", "command"), *each("applied", "applied")),
            plot("tracking error r - y, rad", *each("error", "error")),
        )),
        ("estimates", split(
            "column",
            plot("speed estimate, rad/s", *each("speed", "x2hat")),
            plot("viscous friction theta1, 1/s", *each("theta1", "theta1")),
            plot("Coulomb friction theta2, rad/s^2", *each("theta2", "theta2")),
        )),
        ("timing", split(
            "column",
            plot(
                "the tick, us",
                ("/loop.compute_us", "compute"),
                ("/loop.latency_us", "receive to send"),
                ("/loop.late_us", "late"),
            ),
            plot("overruns and stalls (so far)", ("/loop.overruns", "overruns"), ("/loop.stalls", "stalls")),
            fl.RawMessagesPanel(title="frames", config=fl.RawMessagesConfig(topic_path="/can")),
        )),
    ]  # fmt: skip
    made = fl.Layout(content=fl.TabContainer(tabs=[fl.TabItem(title=t, content=c) for t, c in tabs]))
    return json.dumps(json.loads(made.to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--axis", action="append", help="an axis's name as the run names it (default axis0)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--check", action="store_true", help="exit 1 where the committed file differs")
    args = parse(parser, argv)
    text = layout(args.axis or ["axis0"])
    if args.check:
        if not args.out.exists() or args.out.read_text() != text:
            print(f"{args.out}: out of date; run python -m scripts.foxglove_layout", file=sys.stderr)
            return 1
        return 0
    if args.quick:  # the short mode writes nothing of the docs'
        print(f"a layout of {len(text)} bytes")
        return 0
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
