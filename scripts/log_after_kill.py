"""How much of its traffic a controller killed with SIGKILL leaves out of its log.

    python -m scripts.log_after_kill [--seconds 4]

For .blf, .asc and .mcap: the emulator (real time) serving on 127.0.0.1, a second listener on
its bus recording every frame, and ``drive run --log FILE``; after ``--seconds`` the
controller is killed with SIGKILL (no close, no flush).  The log's last frame is found in
the listener's record: how long before the kill it was on the bus, and how many frames
came after it (those the file lacks).  Of an MCAP log, the decoded channels too: how many
ticks' rows it holds, and how long before the kill the last of them was logged.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import yaml

from drive.base.bus import open_bus
from drive.demo import Emulator
from scripts._args import parse

# the emulated motor's inertia and torque limit (the paper's), as any bus but the emulator's wants
STATED = ("--set", "controller.inertia=1.0", "--set", "controller.torque_limit=100.0")


def one(suffix: str, seconds: float, work: Path) -> str:
    (work / "emulator.yaml").write_text(
        yaml.safe_dump({"serve": {"host": "127.0.0.1", "port": 0}, "mode": "realtime"})
    )
    emulator = Emulator(work / "emulator.yaml", work / "emulator.log")
    url = emulator.wait_for("emulator: serving", timeout=60.0)
    listener = open_bus({"interface": "socketcand", "channel": url})
    listener.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))  # frames flow at once
    seen: list[tuple[float, int, bytes]] = []
    stop = threading.Event()

    def record() -> None:
        while not stop.is_set():
            msg = listener.recv(0.05)
            if msg is not None:
                seen.append((time.time(), msg.arbitration_id, bytes(msg.data)))

    thread = threading.Thread(target=record)
    thread.start()
    log = work / f"traffic{suffix}"
    controller = subprocess.Popen(
        [sys.executable, "-m", "drive", "run", "-i", "socketcand", "-c", url, "--log", str(log), *STATED],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # the run under way (its log begun: a loaded host takes seconds to start the
        # controller), then ``seconds`` of it
        deadline = time.monotonic() + 60.0
        while (not log.exists() or log.stat().st_size < 4096) and time.monotonic() < deadline:
            if controller.poll() is not None:
                raise SystemExit(
                    f"log_after_kill: the controller exited {controller.returncode} before its run"
                )
            time.sleep(0.05)
        time.sleep(seconds)
        controller.send_signal(signal.SIGKILL)
        killed = time.time()
        controller.wait()
        time.sleep(0.3)
    finally:
        stop.set()
        thread.join()
        listener.shutdown()
        emulator.stop()
    absolute = {"relative_timestamp": False} if suffix == ".asc" else {}  # python-can's ASC default
    frames = list(can.LogReader(str(log), **absolute))
    last = (frames[-1].arbitration_id, bytes(frames[-1].data))
    before = [x for x in seen if x[0] <= killed]
    at = max(i for i, x in enumerate(before) if (x[1], x[2]) == last)
    return (
        f"{suffix}: {len(frames)} frames in the file; its last frame was on the bus "
        f"{1e3 * (killed - before[at][0]):.0f} ms before the SIGKILL; {len(before) - at - 1} frames "
        f"after it are missing; its timestamps end {killed - frames[-1].timestamp:.3f} s before the kill"
        + (_rows(log, killed) if suffix == ".mcap" else "")
    )


def _rows(log: Path, killed: float) -> str:
    """What an MCAP log kept of the decoded channels: the loop's rows."""
    from drive.runtime.mcap_log import messages

    with log.open("rb") as f:
        rows = [(t, json.loads(data)["tick"]) for _, t, data in messages(f, "/loop")]
    last_t, last_tick = rows[-1] if rows else (0, 0)
    return (
        f"; decoded channels: {len(rows)} ticks' rows (the last, tick {last_tick}, "
        f"logged {1e3 * (killed - last_t * 1e-9):.0f} ms before the kill)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="how long the controller runs")
    args = parse(parser, argv, seconds=1.5)
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in (".blf", ".asc", ".mcap"):
            print(one(suffix, args.seconds, Path(tmp)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
