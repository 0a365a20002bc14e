"""A robot's buses from one process: 12 MIT-mode axes on 4 buses, 6 moteus axes on 2 CAN-FD buses.

    python -m scripts.quadruped_bench [--seconds 5] [--rounds 3] [--json FILE]

Each case is one ``drive.Loop`` over its buses at 1 kHz, three axes a bus, every bus the
in-process emulator bus in lockstep (``interface: emulator``: each bus's drives answer
inside the send, so a cycle is every command, every drive's sample and every reply):

- ``drive, 12 MIT on 4``: AK80-9 ranges, the law and observer on every axis;
- ``drive, 6 moteus on 2 FD``: frames built and parsed by mjbots's package;
- ``moteus Transport, 6 on 2 FD``: mjbots's own ``Transport.cycle()`` over the same two
  buses, one ``make_position(..., query=True)`` a controller a cycle, the peer of the row
  above (its commands carry no law: a feed-forward torque only).

Per case, the median over ``--rounds`` (the cases run in turn within a round, so that a
drift of the machine's speed touches each alike): wall time a cycle as a user meets it
(``Loop.run`` or the awaited cycle, end to end); the loop's own tick compute p50 and p99
(from a frame in to the commands encoded, without the emulated drives' time), and p99 an
axis; how much faster than real time the lockstep runs; each bus's load as the wire
computes it (:mod:`drive.protocol.busload`); and ours over moteus's, round by round.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from drive.api import settings_of
from drive.protocol import busload
from scripts._args import parse
from scripts._timed import timed_run
from scripts.bench_vendor_loops import FD, TORQUE_ONLY

MIT = {"p_max": 12.5, "v_max": 22.5, "t_max": 18.0}  # an AK80-9's ranges
PER_BUS = 3
RATE_HZ = 1000.0


def _buses(profile: str, count: int, extra: dict[str, Any]) -> list[can.BusABC]:
    axes = [{"node_id": i + 1} for i in range(PER_BUS)]
    keys = {"profile": profile, "axes": axes, "torque_limit": 10.0, **extra}
    return [can.Bus(interface="emulator", channel="default", **keys) for _ in range(count)]


def ours(profile: str, count: int) -> Callable[[int], dict[str, float]]:
    """``count`` buses of ``profile``, three axes each, ``n`` ticks of one loop."""
    extra: dict[str, Any] = {"mit": MIT} if profile == "mit" else FD

    def cycle(n: int) -> dict[str, float]:
        buses = _buses(profile, count, extra)
        controller = {"torque_limit": 10.0, "k1": 7.0}
        entries = [
            {
                "name": f"bus{b}",
                "bus": {"interface": "emulator", "channel": f"bus{b}", **({} if profile == "mit" else FD)},
                "profile": profile,
                **({"mit": MIT} if profile == "mit" else {}),
                "axes": [{"node_id": i + 1, "controller": controller} for i in range(PER_BUS)],
            }
            for b in range(count)
        ]
        # a drive that replies to each frame cannot pace a loop on its own clock; in lockstep
        # the loop ticks on the replies (feedback_wait_s bounds the wait)
        settings = {"buses": entries, "clock": "drive", "feedback_wait_s": 5.0, "duration_s": n / RATE_HZ}
        s, took = timed_run(buses, settings)
        assert s.stop_reason == "duration reached" and s.ticks == n, s.stop_reason
        axes = count * PER_BUS
        return {
            "cycle_us": 1e6 * took / n,
            "tick_compute_p50_us": s.tick_compute_p50_us,
            "tick_compute_p99_us": s.tick_compute_p99_us,
            "p99_per_axis_us": s.tick_compute_p99_us / axes,
            "times_real_time": (n / RATE_HZ) / took,
            "bus_load": bus_share(profile),
        }

    return cycle


def bus_share(profile: str) -> float:
    """One bus's load (every bus carries the same three axes), as the wire computes it."""
    s = settings_of({"profile": profile, "node_id": 1, **({"mit": MIT} if profile == "mit" else {})})
    frames = s.make_profile(1).frames_per_tick(0)
    fd = profile == "moteus"
    return busload.load(frames, RATE_HZ, PER_BUS, 1e6, 5e6 if fd else None)


def moteus_transport(count: int) -> Callable[[int], dict[str, float]]:
    """mjbots's ``Transport.cycle()`` over ``count`` FD buses, three controllers each."""

    def cycle(n: int) -> dict[str, float]:
        import moteus

        rc = dict(can.rc)  # the transport sets python-can's global defaults (fd): restored after
        axes = [{"node_id": i + 1} for i in range(PER_BUS)]
        devices = [
            moteus.PythonCanDevice(
                interface="emulator", channel="default", profile="moteus", axes=axes, torque_limit=10.0, **FD
            )
            for _ in range(count)
        ]
        transport = moteus.Transport(devices)
        ids = range(PER_BUS)
        try:
            addresses = [moteus.DeviceAddress(can_id=i + 1, transport_device=d) for d in devices for i in ids]
            controllers = [moteus.Controller(id=a, transport=transport) for a in addresses]

            async def run() -> float:
                await transport.cycle([c.make_stop() for c in controllers])
                started = time.perf_counter()
                for _ in range(n):
                    commands = [c.make_position(**TORQUE_ONLY) for c in controllers]
                    replies = await transport.cycle(commands)
                    assert len(replies) == len(controllers), len(replies)
                took = time.perf_counter() - started
                await transport.cycle([c.make_stop() for c in controllers])
                return took

            took = asyncio.run(run())
        finally:
            for d in devices:
                d.close()
            can.rc.clear()
            can.rc.update(rc)
        return {"cycle_us": 1e6 * took / n, "times_real_time": (n / RATE_HZ) / took}

    return cycle


CASES: dict[str, Callable[[int], dict[str, float]]] = {
    "drive, 12 MIT on 4": ours("mit", 4),
    "drive, 6 moteus on 2 FD": ours("moteus", 2),
    "moteus Transport, 6 on 2 FD": moteus_transport(2),
}
PEERS = {"drive, 6 moteus on 2 FD": "moteus Transport, 6 on 2 FD"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="drive time a case a round (s)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--only", choices=list(CASES), help="this case alone (no ratio to its peer)")
    args = parse(parser, argv, seconds=0.5, rounds=1)
    n = max(1, round(args.seconds * RATE_HZ))
    cases = {args.only: CASES[args.only]} if args.only else CASES
    rounds: list[dict[str, dict[str, float]]] = []
    for _ in range(args.rounds):
        rounds.append({name: case(n) for name, case in cases.items()})
    out: dict[str, Any] = {"seconds": args.seconds, "rounds": args.rounds, "cases": {}}
    for name in cases:
        keys = rounds[0][name]
        out["cases"][name] = {k: statistics.median(r[name][k] for r in rounds) for k in keys}
    for mine, peer in PEERS.items() if not args.only else ():
        ratios = [r[mine]["cycle_us"] / r[peer]["cycle_us"] for r in rounds]
        out["cases"][mine]["over_peer"] = statistics.median(ratios)
    for name, row in out["cases"].items():
        print(f"{name:30s} " + "  ".join(f"{k} {v:.4g}" for k, v in row.items()))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
