"""Floods against the real-time demo pair, through the emulator's socketcand server.

    python -m scripts.bus_flood [--seconds 3] [--fifo 50] [--drive-with-server]

The emulator (real time) serves its bus on 127.0.0.1; ``drive run`` joins it as a client;
from 0.5 s on, flooding clients write frames on one id through their own sessions, and
read nothing.  The cases are the ones that used to knock every client off the server:
one write of 1,400 frames on 0x7FF, 15 clients at 19,000 frames/s each, and a flood on
0x000, which starves a real bus too.  Each line says how the controller's run ended, its
frames' longest wait for the wire, its ticks' and the drive's lateness, and what the
emulator's bus and server counted.  It exits 1 where a case ended otherwise than it should:
the first three at their duration, the last stopped and named.

The controller and the emulator run at SCHED_FIFO where granted, as on a real-time host,
and the flooders do not: on this project's two-core machine, beside them at one priority,
the controller was held up 10 to 45 ms at a time and some runs lost the drive's watchdog
(what the server's design can answer for is what it delays, not whose turn a shared CPU
gives).  The drive runs in a process of its own (``serve.drive_process``);
``--drive-with-server`` plays it on a thread of the server's, as it was.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from drive.demo import Emulator
from drive.runtime.app import run_controller
from scripts._args import parse

HOST = "127.0.0.1"
# each case, and whether the run is to reach its duration (a flood on 0x000 is to be
# stopped, named, as on a real bus, where it starves everyone)
CASES: dict[str, dict[str, Any]] = {
    "one write of 1,400 frames on 0x7FF": {"arb": 0x7FF, "clients": 1, "rate": 0.0, "burst": 1400},
    "15 clients at 19,000 frames/s on 0x7FF": {"arb": 0x7FF, "clients": 15, "rate": 19_000.0, "burst": 190},
    "a flood on 0x000 at 19,000 frames/s": {
        "arb": 0x000,
        "clients": 1,
        "rate": 19_000.0,
        "burst": 190,
        "stops": "the bus is saturated by id 0x000",
    },
}


def session(port: int, channel: str = "emulator") -> socket.socket:
    sock = socket.create_connection((HOST, port), timeout=5.0)
    opening = f"< open {channel} >".encode()
    for said, answer in ((None, b"< hi >"), (opening, b"< ok >"), (b"< rawmode >", b"< ok >")):
        if said is not None:
            sock.sendall(said)
        got = sock.recv(64)
        if not got.startswith(answer):
            raise RuntimeError(f"the server said {got!r}, expected {answer!r}")
    return sock


def flood(
    sock: socket.socket, arb: int, rate: float, burst: int, until: float, stop: threading.Event
) -> None:
    """``burst`` frames a write, ``rate`` frames/s (0: one write only), until ``until``."""
    chunk = f"< send {arb:03X} 8 1 2 3 4 5 6 7 8 >".encode() * burst
    with contextlib.suppress(OSError):  # the server may close it: that is its own business
        sock.sendall(chunk)
        if rate <= 0:
            return
        every = burst / rate
        due = time.monotonic()
        while not stop.is_set() and time.monotonic() < until:
            due += every
            stop.wait(max(0.0, due - time.monotonic()))
            sock.sendall(chunk)


def flooders(
    port: int, arb: int, clients: int, rate: float, burst: int, start_s: float, seconds: float
) -> None:
    """The flooding clients, in a process of their own (as an attacker's would be, so the
    controller's process does not pay for them)."""
    socks = [session(port) for _ in range(clients)]
    print(" ".join(str(s.getsockname()[1]) for s in socks), flush=True)
    stop = threading.Event()
    time.sleep(start_s)
    until = time.monotonic() + seconds
    threads = [
        threading.Thread(target=flood, args=(s, arb, rate, burst, until, stop), daemon=True) for s in socks
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=seconds + 10)


def run(
    case: dict[str, Any] | None,
    seconds: float,
    work: Path,
    start_s: float = 0.5,
    apart: bool = True,
    fifo: int = 0,
) -> dict[str, Any]:
    """The demo pair for ``seconds`` under ``case`` (None: no flood): the controller's
    summary and the emulator's report.  ``apart``: the drive in a process of its own (the
    default), else on a thread of the server's process, as before; ``fifo``: the
    controller at SCHED_FIFO at this priority and the emulator 10 below (0: neither)."""
    realtime = (
        ({"realtime": {"fifo_priority": fifo}}, {"realtime": {"fifo_priority": max(1, fifo - 10)}})
        if fifo
        else ({}, {})
    )
    settings = {"serve": {"host": HOST, "port": 0, "drive_process": apart}, "mode": "realtime", **realtime[1]}
    (work / "emulator.yaml").write_text(yaml.safe_dump(settings))
    emulator = Emulator(work / "emulator.yaml", work / "emulator.log")
    attacker: subprocess.Popen[str] | None = None
    flooding: set[str] = set()
    try:
        url = emulator.wait_for("emulator: serving", timeout=60.0)
        port = url.rsplit(":", 1)[1].split("/")[0]
        if case is not None:
            args = [port, case["arb"], case["clients"], case["rate"], case["burst"], start_s, seconds]
            attacker = subprocess.Popen(
                [sys.executable, "-m", "scripts.bus_flood", "--flood", *map(str, args)],
                stdout=subprocess.PIPE,
                text=True,
                cwd=Path(__file__).resolve().parents[1],  # where scripts is a package
            )
            assert attacker.stdout is not None
            flooding = {f"client :{p}" for p in attacker.stdout.readline().split()}
        summary = run_controller(
            None,
            {"duration_s": seconds, "controller": {"inertia": 1.0, "torque_limit": 100.0}, **realtime[0]},
            {"interface": "socketcand", "channel": url},
            threading.Event(),
        )
    finally:
        if attacker is not None:
            attacker.kill()
            attacker.wait()
        report = emulator.stop()
    senders = report.get("bus", {}).get("senders", {})
    controller = [v for k, v in senders.items() if k.startswith("client") and k not in flooding]
    return {"summary": summary, "emulator": report, "controller": controller[0] if controller else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="how long each run lasts")
    parser.add_argument(
        "--drive-with-server",
        action="store_true",
        help="the drive on a thread of the server's process (serve.drive_process: false), as it was",
    )
    parser.add_argument(
        "--fifo",
        type=int,
        default=50,
        help="the controller at SCHED_FIFO at this priority, the emulator 10 below, as a real-time "
        "host runs them; the flooders are not (0: neither; where not granted, a note says so)",
    )
    parser.add_argument("--case", choices=["no flood", *CASES], help="this case alone (default: every one)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--flood", nargs=7, help=argparse.SUPPRESS)  # the attacker's own process
    args = parse(parser, argv, seconds=2.0)
    if args.flood:
        port, arb, clients, rate, burst, start_s, seconds = args.flood
        flooders(int(port), int(arb), int(clients), float(rate), int(burst), float(start_s), float(seconds))
        return 0
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, case in {"no flood": None, **CASES}.items():
            if args.case is not None and name != args.case:
                continue
            out = run(case, args.seconds, Path(tmp), apart=not args.drive_with_server, fifo=args.fifo)
            row = figures(name, out)
            print(json.dumps(row) if args.json else row, flush=True)
            expected = (case or {}).get("stops")
            if (expected is None and row["ended"] != "duration reached") or (
                expected is not None and expected not in row["ended"]
            ):
                failed.append(f"{name!r} ended {row['ended'][:120]!r}, expected {expected or 'the duration'}")
    for line in failed:
        print(f"bus_flood: {line}", file=sys.stderr)
    return 1 if failed else 0


def figures(name: str, out: dict[str, Any]) -> dict[str, Any]:
    """A case's line: how the run ended, the controller's frames' and the drive's delays."""
    s, emu, ctl = out["summary"], out["emulator"], out["controller"] or {}
    server = emu.get("server", {})
    return {
        "case": name,
        "ended": s.error or s.stop_reason,
        "ticks": s.ticks,
        "rms_tracking_error": s.rms_tracking_error,
        "controller_max_wait_us": ctl.get("max_wait_us"),
        "controller_refused": ctl.get("refused"),
        "tick_jitter_max_us": s.jitter_max_us,
        "drive_max_late_ms": emu.get("max_late_ms"),
        "bus_load": emu.get("bus", {}).get("load"),
        "server": {k: server.get(k) for k in ("dropped_slow", "violations", "max_turn_ms")},
    }


if __name__ == "__main__":
    sys.exit(main())
