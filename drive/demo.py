"""``drive demo``: the emulator in its own process, the controller against it over loopback.

The emulator is started as a command (``python -m emulator run``), not imported: the
controller package knows nothing of plants.  It serves its bus over socketcand on
127.0.0.1 at a free port and prints the address; the controller connects there with
python-can's own ``socketcand`` interface.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from drive.base.bus import socketcand_config
from drive.errors import BusError, ConfigError
from drive.runtime.app import run_controller
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import check_log_path
from drive.settings.controller import EMULATED_AXIS


def _give_back(cpus: set[int] | None) -> None:
    if cpus is not None:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


class Emulator:
    """The emulator process; its stdout lines are collected by a thread."""

    def __init__(self, config: Path, log: Path, argv: list[str] | None = None) -> None:
        """``argv``: another command to start instead (a benchmark's baseline server)."""
        self._log = log.open("w")
        self._ours = argv is None or "--exit-with-parent" in argv
        # the emulator watches its stdin: when this process dies, however, the pipe closes
        # and the emulator exits with it
        self.proc = subprocess.Popen(
            argv or [sys.executable, "-m", "emulator", "run", "--config", str(config), "--exit-with-parent"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        self.lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def wait_for(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise BusError(f"the emulator did not print {prefix!r} within {timeout:g} s") from None
            if line is None:
                self._log.flush()
                said = [ln for ln in Path(self._log.name).read_text().splitlines() if ln.strip()]
                raise BusError(
                    f"the emulator exited with code {self.proc.wait()} before printing {prefix!r}"
                    + (f": {said[-1].strip()[:200]}" if said else f"; see {self._log.name}")
                )
            self.seen.append(line)
            if line.startswith(prefix):
                return line[len(prefix) :].strip()

    def stop(self) -> dict[str, Any]:
        """End it (our emulator by closing its stdin: it ignores the signals a process
        group receives; another server by SIGTERM), wait, and its final report (its counters)."""
        if self.proc.poll() is None:
            if self._ours:
                assert self.proc.stdin is not None
                with contextlib.suppress(OSError):
                    self.proc.stdin.close()
            else:
                self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        report: dict[str, Any] = {}
        try:
            while (line := self.lines.get(timeout=2.0)) is not None:
                self.seen.append(line)
        except queue.Empty:
            pass
        for line in self.seen:
            if line.startswith("emulator: {"):
                report = json.loads(line[len("emulator: ") :])
        self._log.close()
        return report


def new_run_dir(parent: Path, name: str) -> Path:
    """``parent/name``, created by this call and no other: two demos started in the same
    second get ``name`` and ``name-2``."""
    parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000):
        path = parent / (name if n == 1 else f"{name}-{n}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise ConfigError(f"{parent}: {name} and 998 more run folders exist already")


def run_demo(
    duration: float,
    lockstep: bool,
    log_name: str,
    out: Path | None,
    k1: float,
    stop: threading.Event,
    progress: bool = False,
    plant: str = "lugre",
    reference: str = "chirp",
    foxglove: str | None = None,
) -> RunSummary:
    if out is None:
        check_log_path(Path("runs") / log_name)  # before anything is created
        run_dir = new_run_dir(Path("runs"), time.strftime("demo-%Y%m%d-%H%M%S"))
    else:
        run_dir = out
        check_log_path(run_dir / log_name)
        run_dir.mkdir(parents=True, exist_ok=True)
    emulator_config = {
        "bus": {"interface": "virtual", "channel": f"demo-{os.getpid()}"},
        "serve": {"host": "127.0.0.1", "port": 0},
        "plant": plant,
        "mode": "lockstep" if lockstep else "realtime",
        "truth": True,
        "inertia": EMULATED_AXIS[0],
        "torque_limit": EMULATED_AXIS[1],
    }
    emulator_path = run_dir / "emulator.yaml"
    emulator_path.write_text(yaml.safe_dump(emulator_config, sort_keys=False))
    controller_config: dict[str, Any] = {
        "duration_s": duration,
        "controller": {
            "k1": k1,
            # the emulated motor's, as its settings above say
            "inertia": EMULATED_AXIS[0],
            "torque_limit": EMULATED_AXIS[1],
            **({"hydraulic": {}} if plant == "hydraulic" else {}),
        },
        "reference": {"type": reference},
        # lockstep runs at the pace of two processes, not of the drive's clock
        **({"feedback_wait_s": 5.0} if lockstep else {}),
        "log": {"file": str(run_dir / log_name), "foxglove": foxglove},
    }
    cpus: set[int] | None = None
    if lockstep:
        # both processes on one CPU: each round trip then wakes no second, idle core
        # (set before the emulator is spawned, which inherits it; given back after the run:
        # a program that ran the demo, and what it starts next, would stay on one CPU)
        with contextlib.suppress(OSError, AttributeError):
            cpus = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {min(cpus)})
    try:
        emulator = Emulator(emulator_path, run_dir / "emulator.log")
    except BaseException:
        _give_back(cpus)
        raise
    try:
        url = emulator.wait_for("emulator: serving", timeout=20.0)
        # host, port and channel, as python-can takes them: can.Bus(**bus) and can.logger open it
        controller_config["bus"] = socketcand_config({"interface": "socketcand", "channel": url})
        controller_path = run_dir / "controller.yaml"
        controller_path.write_text(yaml.safe_dump(controller_config, sort_keys=False))
        summary = run_controller(str(controller_path), {}, {}, stop, progress=progress)
    finally:
        report = emulator.stop()
        _give_back(cpus)
    summary.watchdog_faults = report.get("watchdog_faults")
    summary.emulator = report
    summary.run_dir = str(run_dir)
    (run_dir / "summary.json").write_text(json.dumps(summary.as_dict(), indent=2) + "\n")
    try:
        from drive.tuning.report import make_report

        summary.plots = [str(p) for p in make_report(run_dir)]
    except ImportError as exc:
        summary.plots = str(exc)
    except Exception as exc:  # a plot that fails is a line beside the summary, never its end
        summary.plots = f"no plots: {type(exc).__name__}: {exc}"
    return summary
