"""Floods against the real-time demo pair, through the emulator's socketcand server.

    python -m scripts.bus_flood [--seconds 3]

The emulator (real time) serves its bus on 127.0.0.1; ``drive run`` joins it as a client;
from 0.5 s on, flooding clients write frames on one id through their own sessions, and
read nothing.  The cases are the ones that used to knock every client off the server:
one write of 1,400 frames on 0x7FF, 15 clients at 19,000 frames/s each, and a flood on
0x000, which starves a real bus too.  Each line says how the controller's run ended, its
frames' longest wait for the wire and what the emulator's bus and server counted.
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
CASES = {
    "one write of 1,400 frames on 0x7FF": {"arb": 0x7FF, "clients": 1, "rate": 0.0, "burst": 1400},
    "15 clients at 19,000 frames/s on 0x7FF": {"arb": 0x7FF, "clients": 15, "rate": 19_000.0, "burst": 190},
    "a flood on 0x000 at 19,000 frames/s": {"arb": 0x000, "clients": 1, "rate": 19_000.0, "burst": 190},
}


def session(port: int) -> socket.socket:
    sock = socket.create_connection((HOST, port), timeout=5.0)
    for said, answer in ((None, b"< hi >"), (b"< open emulator >", b"< ok >"), (b"< rawmode >", b"< ok >")):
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


def run(case: dict[str, Any] | None, seconds: float, work: Path, start_s: float = 0.5) -> dict[str, Any]:
    """The demo pair for ``seconds`` under ``case`` (None: no flood): the controller's
    summary and the emulator's report."""
    settings = {"serve": {"host": HOST, "port": 0}, "mode": "realtime"}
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
            {"duration_s": seconds, "controller": {"inertia": 1.0, "torque_limit": 100.0}},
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
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--flood", nargs=7, help=argparse.SUPPRESS)  # the attacker's own process
    args = parse(parser, argv, seconds=0.5)
    if args.flood:
        port, arb, clients, rate, burst, start_s, seconds = args.flood
        flooders(int(port), int(arb), int(clients), float(rate), int(burst), float(start_s), float(seconds))
        return 0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, case in {"no flood": None, **CASES}.items():
            out = run(case, args.seconds, Path(tmp))
            s, emu, ctl = out["summary"], out["emulator"], out["controller"] or {}
            rows.append(
                {
                    "case": name,
                    "ended": s.error or s.stop_reason,
                    "ticks": s.ticks,
                    "rms_tracking_error": s.rms_tracking_error,
                    "controller_max_wait_us": ctl.get("max_wait_us"),
                    "controller_refused": ctl.get("refused"),
                    "bus_load": emu.get("bus", {}).get("load"),
                    "server": {k: emu.get("server", {}).get(k) for k in ("dropped_slow", "violations")},
                }
            )
            print(json.dumps(rows[-1]) if args.json else rows[-1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
