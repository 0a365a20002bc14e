"""Processes that serve run after run and clean up after themselves, as users run them."""

from __future__ import annotations

import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from drive.runtime.app import run_controller
from drive.settings.emulator import ServeSettings
from tests.conftest import EMULATED_MOTOR, STATED, read_terminal, run_cli, wait_for_log


def drive(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return run_cli("-m", "drive", *args, timeout=timeout)


def test_only_loopback_unless_allowed() -> None:
    assert ServeSettings(host="::1").host == "::1"
    with pytest.raises(ValueError, match="not a loopback address"):
        ServeSettings(host="0.0.0.0")
    assert ServeSettings(host="0.0.0.0", allow_remote=True).allow_remote


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_one_emulator_serves_run_after_run(emulator_process: Callable[..., Any], mode: str) -> None:
    _, url = emulator_process(mode=mode)
    bus = {"interface": "socketcand", "channel": url}
    overrides: dict[str, Any] = {
        "duration_s": 0.5,
        "controller": EMULATED_MOTOR,
        # real time: what is tested is the serving, so a stall of this shared host of up to
        # 0.5 s is tolerated (CI once starved the emulator 50 ms: a true "no feedback" stop)
        **({"feedback_wait_s": 5.0} if mode == "lockstep" else {"feedback_timeout_ticks": 500}),
    }
    for _ in range(3):
        summary = run_controller(None, overrides, bus, threading.Event())
        assert summary.error is None, summary.error
        assert summary.ticks == 500
        # the chirp starts at 1 rad, the axis where the last run left it: an axis that did not
        # follow would keep an RMS error near 1 rad over these 0.5 s (0.58 to 0.60 here)
        assert math.isfinite(summary.rms_tracking_error) and summary.rms_tracking_error < 0.8


def test_a_latched_fault_is_reported_at_start_and_cleared_on_request(
    emulator_process: Callable[..., Any], tmp_path: Path
) -> None:
    # real time: the watchdog of a drive whose controller died is the wall clock's; the
    # runs that must go on tolerate a stall of this host of up to 0.5 s
    _, url = emulator_process(mode="realtime", watchdog_ms=200.0)
    tolerant = tmp_path / "tolerant.yaml"
    tolerant.write_text("feedback_timeout_ticks: 500\ncontroller: {inertia: 1.0, torque_limit: 100.0}\n")
    bus = ["--config", str(tolerant), "-i", "socketcand", "-c", url]
    first = subprocess.Popen(
        [sys.executable, "-m", "drive", "run", *bus, "--duration", "30"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(1.5)  # let it run, then kill it: the drive's watchdog faults, as a real one's would
    first.kill()
    first.wait(timeout=10)
    time.sleep(0.6)  # longer than the watchdog
    again = drive("run", *bus, "--duration", "0.5")
    assert again.returncode == 1
    assert again.stderr.strip().splitlines()[-1] == (
        "drive: error: the drive is in fault from before this run (Watchdog): clear it with "
        "'drive clear-fault --config FILE', or set clear_faults: true; zero torque delivered and "
        "acknowledged (axis0 Fault)"
    )
    cleared = drive("clear-fault", *bus)
    assert cleared.returncode == 0, cleared.stderr
    assert drive("run", *bus, "--duration", "0.5").returncode == 0
    # or in one go, with the setting
    killed = subprocess.Popen([sys.executable, "-m", "drive", "run", *bus, "--duration", "30"])
    time.sleep(1.5)
    killed.kill()
    killed.wait(timeout=10)
    time.sleep(0.6)
    config = tmp_path / "c.yaml"
    config.write_text(tolerant.read_text() + "clear_faults: true\nduration_s: 0.5\n")
    assert drive("run", "--config", str(config), *bus[2:]).returncode == 0


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_killing_the_demo_leaves_no_emulator_behind(tmp_path: Path) -> None:
    demo = subprocess.Popen(
        [sys.executable, "-m", "drive", "demo", "--duration", "30", "--out", str(tmp_path / "run")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30
    emulators: list[int] = []
    while not (tmp_path / "run" / "traffic.blf").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # waiting for the run to be under way
    emulators = _children(demo.pid)
    assert emulators, "the demo started no emulator"
    demo.kill()
    demo.wait(timeout=10)
    deadline = time.monotonic() + 2.0
    while any(_alive(p) for p in emulators) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in emulators)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".mcap"])
def test_a_full_disk_stops_the_run_names_the_file_and_counts_what_it_holds(
    emulator_process: Callable[..., Any], tmp_path: Path, suffix: str
) -> None:
    _, url = emulator_process(mode="lockstep")
    log = tmp_path / f"traffic{suffix}"

    def small_files() -> None:  # the disk is full at 64 KiB for this process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))

    command = [
        "-m",
        "drive",
        "run",
        "-i",
        "socketcand",
        "-c",
        url,
        "--duration",
        "10",
        "--log",
        str(log),
        "--json",
        *STATED,
    ]
    proc = subprocess.run(
        [sys.executable, *command],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=small_files,
    )
    assert proc.returncode == 1, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["ticks"] < 5000  # stopped long before the 10 s
    assert f"traffic log {log}: writing failed" in proc.stderr
    assert summary["log_unlogged_frames"] > 0
    assert len(proc.stderr.strip().splitlines()) == 1
    # the file holds exactly what the summary says, and reads back whole
    assert summary["log_frames"] == sum(1 for _ in can.LogReader(str(log))) > 100
    if suffix == ".blf":  # and its header says so, as a cleanly closed file's does
        with can.BLFReader(str(log)) as blf:
            assert blf.object_count == summary["log_frames"]


def test_progress_is_one_line_on_a_terminal_and_nothing_in_a_pipe(tmp_path: Path) -> None:
    import pty

    args = [sys.executable, "-m", "drive", "demo", "--lockstep", "--duration", "1", "--out"]
    piped = subprocess.run([*args, str(tmp_path / "a")], capture_output=True, text=True, timeout=120)
    assert piped.returncode == 0, piped.stderr
    assert "\r" not in piped.stdout
    leader, follower = pty.openpty()
    proc = subprocess.Popen([*args, str(tmp_path / "b")], stdout=follower, stderr=subprocess.DEVNULL)
    os.close(follower)
    out = read_terminal(leader)
    proc.wait(timeout=60)
    text = out.decode()
    assert proc.returncode == 0
    updates = [u for u in text.split("\r") if "ticks" in u and "th1hat" in u]
    assert len(updates) >= 2  # updated in place
    assert re.search(r"ticks +1000 ", text)


def test_both_commands_say_their_version_and_build() -> None:
    from drive import __version__
    from drive.base.version import build_name

    build = build_name()
    for prog in ("drive", "emulator"):
        proc = run_cli("-m", prog, "--version")
        assert proc.returncode == 0
        assert proc.stdout.strip() == f"{prog} {__version__} ({build})"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_to_the_demos_process_group_lets_its_safe_stop_reach_the_drive(
    tmp_path: Path, sig: signal.Signals
) -> None:
    """A signal to the demo's whole process group, as Ctrl-C at a terminal (SIGINT), a
    closed terminal (SIGHUP), timeout(1) or systemd stopping a unit (SIGTERM) send it: the
    emulator waits for the controller's safe stop, so the log ends with zero torque,
    Disable and the drive's answer that it is Disabled."""
    import can

    from drive.protocol.codec import Codec

    out = tmp_path / "run"
    demo = subprocess.Popen(
        # lockstep: no wall-clock timeout to trip on a loaded machine; the signals are the same
        [
            sys.executable,
            "-m",
            "drive",
            "demo",
            "--lockstep",
            "--duration",
            "60",
            "--out",
            str(out),
            "--log",
            "t.log",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell gives a job
    )
    try:
        wait_for_log(out / "t.log", 20_000)
        (emulator,) = _children(demo.pid)
        status = Path(f"/proc/{emulator}/status").read_text()
        ignored = int(re.search(r"SigIgn:\s*([0-9a-f]+)", status).group(1), 16)  # type: ignore[union-attr]
        assert ignored & (1 << (sig - 1)), f"the demo's emulator must outlive {sig.name}"
        os.killpg(demo.pid, sig)
        _, err = demo.communicate(timeout=60)
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
    assert demo.returncode == 0, err
    codec = Codec()
    frames = list(can.LogReader(str(out / "t.log")))
    ours = [m for m in frames if not m.is_rx]
    assert codec.command.decode(ours[-2].data).torque == 0.0
    assert codec.control.decode(ours[-1].data).command == "Disable"
    after = [m for m in frames[frames.index(ours[-1]) :] if m.arbitration_id == codec.status.frame_id]
    assert after and codec.status.decode(after[-1].data).state == "Disabled"


def test_two_demos_in_the_same_second_get_their_own_run_folders(tmp_path: Path) -> None:
    from drive.demo import new_run_dir

    first = new_run_dir(tmp_path / "runs", "demo-20261215-120000")
    second = new_run_dir(tmp_path / "runs", "demo-20261215-120000")
    assert first != second and first.is_dir() and second.is_dir()
    assert second.name == "demo-20261215-120000-2"


def test_clear_fault_with_no_drive_on_the_bus_says_no_drive_answered() -> None:
    proc = drive("clear-fault", "-i", "virtual", "-c", "nobody-here")
    assert proc.returncode == 1
    assert proc.stderr.strip() == "drive: error: no drive answered the fault reset: axis0"
