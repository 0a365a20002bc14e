"""The emulator's socketcand server under attack while a real-time run goes on through it.

    python -m scripts.server_attack [--duration S] [--json]

Starts the emulator (real time, LuGre) serving on 127.0.0.1, then ``drive run`` against it
for ``--duration`` seconds of real time, and meanwhile, from this process, in waves:

- 60 complete sessions held open (handshake done, every frame read: the server writes
  each frame to all of them), with the cap raised to 100 so that they all get in;
- 10 sessions that never read what the server sends them;
- 20 clients killed with SIGKILL once joined (forked children);
- connections that send random bytes, that reset (RST) after joining, and one
  oversized message (10 MB without a '>');
- frames that are not the protocol (DLC 300, an id of 12 bits).

It prints the run's summary (ticks, drive fault, stop reason), the server's counts, and
the emulator's resident memory before, during and after the attacks.  Every address is
127.0.0.1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import selectors
import signal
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
from scripts._args import parse

HOST = "127.0.0.1"


def rss_mib(pid: int | str = "self") -> float:
    """The resident memory of process ``pid``, MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


REFUSED = "refused"  # the outcome of a session the server turned away with its error line


def join(port: int, channel: str, timeout: float = 5.0) -> socket.socket | str:
    """A session through its handshake; else what the server said instead: its ``< error ...
    >`` line (a refusal), or how it failed without one."""
    try:
        sock = socket.create_connection((HOST, port), timeout=timeout)
    except OSError as exc:
        return f"no connection: {exc}"
    try:
        for send, expect in (
            (b"", b"< hi >"),
            (f"< open {channel} >".encode(), b"< ok >"),
            (b"< rawmode >", b"< ok >"),
        ):
            if send:
                sock.sendall(send)
            said = sock.recv(64)
            if not said.startswith(expect):
                sock.close()
                return said.decode("ascii", "replace") if said.startswith(b"< error ") else f"said {said!r}"
        return sock
    except OSError as exc:
        sock.close()
        return f"closed without a word: {exc}"


def outcome(joined: socket.socket | str) -> str:
    """``joined`` as a tally's key: served, refused (full, with its line), or what went wrong."""
    if isinstance(joined, socket.socket):
        return "served"
    return REFUSED if joined.startswith("< error server full") else joined


class Readers:
    """Sessions held open whose frames are read (and thrown away) by one thread."""

    def __init__(self) -> None:
        self.selector = selectors.DefaultSelector()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self.bytes = 0

    def add(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self.selector.register(sock, selectors.EVENT_READ)

    def _run(self) -> None:
        while not self.stop.is_set():
            for key, _ in self.selector.select(0.1) if self.selector.get_map() else []:
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                try:
                    data = sock.recv(65536)
                except OSError:
                    data = b""
                if not data:
                    self.selector.unregister(sock)
                    sock.close()
                self.bytes += len(data)
            if not self.selector.get_map():
                time.sleep(0.05)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        for key in list(self.selector.get_map().values()):
            with contextlib.suppress(OSError):
                key.fileobj.close()  # type: ignore[union-attr]


def killed_children(port: int, channel: str, count: int) -> dict[str, int]:
    """``count`` forked clients that join, then die by SIGKILL; their outcomes, counted."""
    pids = []
    ready_r, ready_w = os.pipe()
    for _ in range(count):
        pid = os.fork()
        if pid == 0:  # the child: join, say how it went in one line, and wait to be killed
            os.close(ready_r)
            said = outcome(join(port, channel))
            os.write(ready_w, said.replace("\n", " ").encode()[:200] + b"\n")
            time.sleep(60)
            os._exit(0)
        pids.append(pid)
    os.close(ready_w)
    tally: dict[str, int] = {}
    with os.fdopen(ready_r, "rb") as ready:
        for _ in range(count):
            said = ready.readline().decode().strip()
            tally[said] = tally.get(said, 0) + 1
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    for pid in pids:
        os.waitpid(pid, 0)
    return tally


def hostile(port: int, channel: str, rng: random.Random) -> dict[str, int]:
    """One of each: random bytes, a reset after joining, an oversized message, bad frames."""
    said: dict[str, int] = {}
    for name, payload in (
        ("random bytes", bytes(rng.getrandbits(8) for _ in range(4096))),
        ("oversized message", b"< send 101 8 " + b"f" * 10_000_000),
        ("dlc 300", b"< send 101 12C " + b"0 " * 300 + b">"),
        ("12-bit id", b"< send FFF 1 0 >"),
    ):
        sock = join(port, channel) if name != "random bytes" else socket.create_connection((HOST, port), 5)
        if isinstance(sock, str):
            said[name] = 0
            continue
        with contextlib.suppress(OSError):
            sock.sendall(payload)
        sock.close()
        said[name] = 1
    reset = join(port, channel)
    if not isinstance(reset, str):
        reset.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        reset.close()
    said["reset"] = int(not isinstance(reset, str))
    return said


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of the real-time run")
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    args = parse(parser, argv, duration=2.0, mode="lockstep")
    result = run(args.duration, args.mode)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0 if result["drive_fault"] is None and result["run_error"] is None else 1


def run(duration: float, mode: str = "realtime") -> dict[str, Any]:
    """The run and the attacks; ``mode: lockstep`` makes the run's numbers deterministic
    (the tests compare them with the offline loop), ``realtime`` is the demo's."""
    work = Path(tempfile.mkdtemp(prefix="server-attack-"))
    # room for every attacker at once (the default cap, 16, would refuse most of them: the
    # tests show the cap); so the server carries 60 readers beside the run
    config = {"serve": {"host": HOST, "port": 0, "max_clients": 100}, "mode": mode, "plant": "lugre"}
    (work / "emulator.yaml").write_text(yaml.safe_dump(config))
    emulator = Emulator(work / "emulator.yaml", work / "emulator.log")
    url = emulator.wait_for("emulator: serving", timeout=60.0)
    port = int(url.rsplit(":", 1)[1].split("/")[0])
    channel = url.rsplit("/", 1)[1]
    (work / "controller.yaml").write_text(
        # the emulated motor's inertia and torque limit, stated as any bus but the emulator's wants
        yaml.safe_dump(
            {
                "controller": {"inertia": 1.0, "torque_limit": 100.0},
                **({"feedback_wait_s": 30.0} if mode == "lockstep" else {}),
            }
        )
    )
    controller = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "drive",
            "run",
            "--config",
            str(work / "controller.yaml"),
            "--json",
            "-i",
            "socketcand",
            "-c",
            url,
            "--duration",
            str(duration),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rng = random.Random(1)
    quiet: list[socket.socket] = []
    memory: dict[str, float] = {}
    waves = 0
    # every session tried, by kind, counted by its outcome: served, refused (with the server's
    # line) or anything else, which the server must never give
    sessions: dict[str, dict[str, int]] = {"held open": {}, "never read": {}, "killed": {}}

    def count(kind: str, said: str, n: int = 1) -> None:
        sessions[kind][said] = sessions[kind].get(said, 0) + n

    hostile_sent: dict[str, int] = {}
    try:
        time.sleep(min(2.0, duration / 5) if mode == "realtime" else 0.5)  # the run is under way
        memory["before"] = rss_mib(emulator.proc.pid)
        end = time.monotonic() + duration * 0.6
        while (time.monotonic() < end or mode == "lockstep") and controller.poll() is None:
            held = Readers()  # 60 sessions at once, beside the never-readers: the cap refuses the rest
            for _ in range(60):
                joined = join(port, channel)
                count("held open", outcome(joined))
                if not isinstance(joined, str):
                    held.add(joined)
            time.sleep(0.3)
            held.close()
            for sock in quiet[:-10] if waves % 3 == 2 else []:
                sock.close()  # never-readers the server has not dropped yet
            quiet = quiet[-10:] if waves % 3 == 2 else quiet
            for _ in range(10):  # they stay, reading nothing, until the server drops them
                joined = join(port, channel)
                count("never read", outcome(joined))
                if not isinstance(joined, str):
                    joined.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
                    quiet.append(joined)
            for _ in range(4):
                for said, n in killed_children(port, channel, 5).items():
                    count("killed", said, n)
            for name, n in hostile(port, channel, rng).items():
                hostile_sent[name] = hostile_sent.get(name, 0) + n
            waves += 1
            memory[f"wave {waves}"] = rss_mib(emulator.proc.pid)
        memory["after attacks"] = rss_mib(emulator.proc.pid)
        out, err = controller.communicate(timeout=duration + 60)
        memory["at the end"] = rss_mib(emulator.proc.pid)
    finally:
        for sock in quiet:
            sock.close()
        if controller.poll() is None:
            controller.kill()
        report = emulator.stop()
    summary = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    return {
        "duration_s": duration,
        "attack_waves": waves,
        "sessions": sessions,
        "hostile": hostile_sent,
        "ticks": summary.get("ticks"),
        "theta1_hat": summary.get("theta1_hat"),
        "theta2_hat": summary.get("theta2_hat"),
        "stop_reason": summary.get("stop_reason"),
        "run_error": summary.get("error", err.strip()[-300:] or "no summary"),
        "drive_fault": report.get("fault") if report.get("fault") != "None" else None,
        "watchdog_faults": report.get("watchdog_faults"),
        "server": report.get("server"),
        "emulator_rss_mib": {
            k: round(v, 1) for k, v in memory.items() if not k.startswith("wave") or k == f"wave {waves}"
        },
        "emulator_rss_max_mib": round(max(memory.values()), 1),
        "rss_growth_mib": round(max(memory.values()) - memory["before"], 1),
        "rss_after_attacks_to_end_mib": round(memory["at the end"] - memory["after attacks"], 1),
    }


if __name__ == "__main__":
    sys.exit(main())
