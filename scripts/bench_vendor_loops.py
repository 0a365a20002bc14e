"""The controller's tick against the vendors' own command-and-query loops, on one bus.

    python -m scripts.bench_vendor_loops [--cycles 2000] [--rounds 5] [--json FILE]

All four run on the in-process emulator bus in lockstep (``interface: emulator``: the
emulated drive answers inside each send), so each cycle is a command, the drive's sample
and its reply, timed as its user meets it:

- ``drive, moteus``: ``drive.Loop`` on the moteus profile (frames built and parsed by
  mjbots's package), the whole run of ``--cycles`` ticks: wall time / ticks;
- ``moteus.Controller``: mjbots's own ``set_position(..., query=True)`` over its python-can
  transport (``moteus.PythonCan``), awaited ``--cycles`` times;
- ``drive, MIT mode``: ``drive.Loop`` on the MIT profile (an AK80-9's ranges);
- ``DFKI CanMotorController``: mini-cheetah-motor-driver-socketcan's ``send_rad_command``
  on its own raw-socket layout, the socket a stand-in on the same bus (as in
  tests/test_mit_drivers.py); its 100 us busy wait for the reply is part of its cycle.

The four run in turn, ``--rounds`` times (the machine's speed drifts; pairs in one round
are next to each other): per cycle, the median over the rounds, and each of ours over
its vendor's peer in the same round, as a ratio.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import statistics
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from scripts._args import parse
from scripts._timed import timed_run

MOTEUS = {"profile": "moteus", "node_id": 1}
MIT = {"profile": "mit", "node_id": 1, "mit": {"p_max": 12.5, "v_max": 22.5, "t_max": 18.0}}
FD = {"fd": True, "data_bitrate": 5_000_000}
# mjbots's command of a feed-forward torque alone (no position or speed loop), with a query
TORQUE_ONLY: dict[str, Any] = {
    "position": math.nan,
    "velocity": 0.0,
    "feedforward_torque": 0.1,
    "kp_scale": 0.0,
    "kd_scale": 0.0,
    "query": True,
}


def ours(profile: dict[str, Any], fd: bool) -> Callable[[int], float]:
    def cycle(n: int) -> float:
        bus = can.Bus(
            interface="emulator",
            channel="default",
            torque_limit=10.0,
            mode="lockstep",
            **profile,
            **(FD if fd else {}),
        )
        settings = {
            **profile,
            "clock": "drive",
            "feedback_wait_s": 5.0,
            "duration_s": n * 1e-3,
            "controller": {"torque_limit": 10.0, "k1": 7.0},
        }
        summary, took = timed_run([bus], settings)
        ticks = summary.ticks
        assert ticks == n, ticks
        return took / ticks

    return cycle


def moteus_controller(n: int) -> float:
    import moteus

    rc = dict(can.rc)  # the transport sets python-can's global defaults (fd): restored after
    transport = moteus.PythonCan(
        interface="emulator", channel="default", torque_limit=10.0, mode="lockstep", **MOTEUS, **FD
    )
    try:
        c = moteus.Controller(id=1, transport=transport)

        async def loop() -> float:
            await c.set_stop()
            started = time.perf_counter()
            for _ in range(n):
                await c.set_position(**TORQUE_ONLY)
            took = time.perf_counter() - started
            await c.set_stop()
            return took / n

        return asyncio.run(loop())
    finally:
        transport.close()
        can.rc.clear()
        can.rc.update(rc)


def dfki(n: int) -> float:
    from motor_driver import canmotorlib

    from tests.test_mit_drivers import RawSocket

    # the motor's silence after set zero (a real one's: about a second) short, as the driver's wait
    keys = {**MIT, "mit": {**MIT["mit"], "zero_silence_ms": 20.0}}
    bus = can.Bus(interface="emulator", channel="default", torque_limit=18.0, mode="lockstep", **keys)
    raw = RawSocket(bus)
    real = canmotorlib.socket
    saved = (
        canmotorlib.socket,
        canmotorlib.set_zero_sleep,
        canmotorlib.CanMotorController.can_socket_declared,
    )
    canmotorlib.socket = types.SimpleNamespace(  # the driver's socket, on the emulator's bus
        socket=lambda *args: raw,
        **{k: getattr(real, k) for k in ("AF_CAN", "SOCK_RAW", "CAN_RAW", "SOL_CAN_RAW", "CAN_RAW_LOOPBACK")},
    )
    canmotorlib.set_zero_sleep = 0.03  # its wait after set zero (1.5 s for a real motor), scaled likewise
    canmotorlib.CanMotorController.can_socket_declared = False
    try:
        with contextlib.redirect_stdout(None):  # it prints its every step
            motor = canmotorlib.CanMotorController("can0", motor_id=1, motor_type="AK80_9_V1p1")
            motor.enable_motor()
            started = time.perf_counter()
            for _ in range(n):
                motor.send_rad_command(0.0, 0.0, 0.0, 0.0, 0.1)
            took = time.perf_counter() - started
            motor.disable_motor()
        return took / n
    finally:
        canmotorlib.socket, canmotorlib.set_zero_sleep, canmotorlib.CanMotorController.can_socket_declared = (
            saved
        )
        bus.shutdown()


RUNS: dict[str, Callable[[int], float]] = {
    "drive, moteus": ours(MOTEUS, True),
    "moteus.Controller": moteus_controller,
    "drive, MIT mode": ours(MIT, False),
    "DFKI CanMotorController": dfki,
}
PEERS = {"drive, moteus": "moteus.Controller", "drive, MIT mode": "DFKI CanMotorController"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parse(parser, None, cycles=100, rounds=1)
    times: dict[str, list[float]] = {name: [] for name in RUNS}
    for run in RUNS.values():  # once each, untimed: imports, first allocations
        run(50)
    for _ in range(args.rounds):
        for name, run in RUNS.items():
            times[name].append(run(args.cycles))
    print(f"{args.cycles} cycles x {args.rounds} rounds, in-process emulator bus, lockstep")
    print("| loop | us per cycle, median (min to max) | ours / vendor's, median of rounds (min to max) |")
    print("|---|---|---|")
    result: dict[str, Any] = {"cycles": args.cycles, "rounds": args.rounds, "runs": {}}
    for name, ts in times.items():
        us = [1e6 * t for t in ts]
        ratio = ""
        entry: dict[str, Any] = {"us": us}
        if name in PEERS:
            rs = [a / b for a, b in zip(ts, times[PEERS[name]], strict=True)]
            ratio = f"{statistics.median(rs):.2f} ({min(rs):.2f} to {max(rs):.2f})"
            entry["ratio"] = rs
        print(f"| {name} | {statistics.median(us):.1f} ({min(us):.1f} to {max(us):.1f}) | {ratio} |")
        result["runs"][name] = entry
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
