"""An hour of drive time in one process, its resident memory read every minute.

    python -m scripts.soak [--seconds 3600] [--log FILE] [--json]

The controller and the emulated drive (LuGre plant) run in lockstep through the
in-process emulator bus, as ``drive run -i emulator -c default`` does, with the traffic
log off: what grows here grows per tick in the loop, its statistics, the drive or the
plant.  ``--log``: with that traffic log (``.blf``, ``.mcap`` ...) written, what its
writer keeps counts too.  Prints the RSS (MiB) at each minute of drive time, the growth
from the end of the first minute, and the log's size.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path
from typing import Any

import drive.runtime.app as app
from scripts._args import parse


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3600.0, help="drive time (default an hour)")
    parser.add_argument("--log", help="write this traffic log meanwhile (default: none)")
    parser.add_argument("--json", action="store_true")
    args = parse(parser, argv, seconds=2.0)
    minutes: dict[int, float] = {}

    def each_minute(loop: Any) -> None:
        ticks = loop.stats.ticks
        if ticks % 60_000 == 0:
            minutes[ticks // 60_000] = round(rss_mib(), 2)

    app.show_progress = each_minute  # the loop calls it every quarter second of drive time
    summary = app.run_controller(
        None,
        {"duration_s": args.seconds, "telemetry_every": 0, "log": {"file": args.log}},
        {"interface": "emulator", "channel": "default"},
        threading.Event(),
        progress=True,
    )
    first = minutes.get(1, float("nan"))
    result = {
        "ticks": summary.ticks,
        "error": summary.error,
        "rss_mib_by_minute": minutes,
        "growth_after_first_minute_mib": round(max(minutes.values()) - first, 2) if minutes else None,
        "log_mib": round(Path(args.log).stat().st_size / 2**20, 1) if args.log else None,
    }
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0 if summary.error is None else 1


if __name__ == "__main__":
    sys.exit(main())
