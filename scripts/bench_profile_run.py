"""One lockstep run of a drive profile on the in-process emulator bus, for timing from
outside: the whole process, as a user meets it, of the tree in the current directory.

    git worktree add /tmp/old <commit>
    farm-bench -n 11 --vs "sh -c 'cd /tmp/old && exec python $PWD/scripts/bench_profile_run.py mit'" \\
        -- python scripts/bench_profile_run.py mit

``drive.Loop`` for ``--seconds`` (5) against the emulated drive of the profile (``mit``: an
AK80-9, ``moteus``: over CAN FD, ``builtin``), in lockstep; it fails where the run does not
finish clean.  The tree imported is the current directory's, so that the same file times
another checkout.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.getcwd())  # the tree to time: this directory's, not this file's

from scripts._args import parse

DRIVES = {
    "mit": ({"profile": "mit", "node_id": 1, "mit": {"preset": "ak80-9"}}, {}),
    "moteus": ({"profile": "moteus", "node_id": 1}, {"fd": True, "data_bitrate": 5_000_000}),
    "builtin": ({}, {}),
}


def main() -> int:
    import can

    import drive as api

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("profile", nargs="?", choices=sorted(DRIVES), default="mit")
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parse(parser, None, seconds=0.2)
    keys, bus_keys = DRIVES[args.profile]
    bus = can.Bus(
        interface="emulator", channel="default", mode="lockstep", torque_limit=10.0, **keys, **bus_keys
    )
    settings = {
        **keys,
        "clock": "drive",
        "feedback_wait_s": 5.0,
        "controller": {"torque_limit": 10.0, "k1": 7.0},
    }
    try:
        with api.Loop(bus, settings) as loop:
            loop.run(seconds=args.seconds)
    finally:
        bus.shutdown()
    summary = loop.summary()
    ticks = round(args.seconds * 1000)
    if summary.error is not None or summary.ticks != ticks:
        print(f"bench_profile_run: {summary.ticks} of {ticks} ticks: {summary.error}", file=sys.stderr)
        return 1
    print(f"{args.profile}: {summary.ticks} ticks in lockstep")
    return 0


if __name__ == "__main__":
    sys.exit(main())
