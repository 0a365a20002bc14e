"""``drive monitor``: what it shows of a run, that it sends nothing, and its screen in a terminal."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

import drive
from drive.core.encoder import quantum
from drive.monitor import BARS, CLEAR, View, run_monitor, sparkline
from drive.protocol.codec import Codec
from drive.protocol.profiles.builtin import BuiltinProfile
from tests.conftest import STATED, read_terminal, wait_for_log


def test_a_sparkline_scales_to_its_own_range() -> None:
    assert sparkline([0.0, 1.0, 2.0, 3.0], 10) == BARS[0] + BARS[2] + BARS[5] + BARS[7]
    assert sparkline([5.0] * 3, 10) == BARS[0] * 3  # flat
    assert sparkline([1.0, float("nan")], 10) == BARS[0]
    assert len(sparkline(range(100), 20)) == 20


def test_the_view_of_a_logged_run_says_what_its_summary_says(tmp_path: Path) -> None:
    log = tmp_path / "t.blf"
    bus = can.Bus(interface="emulator")
    try:
        with drive.Loop(bus, {"controller": {"k1": 7.0}}, log=log) as loop:
            loop.run(seconds=1.0)
    finally:
        bus.shutdown()
    summary = loop.summary()
    codec = Codec()
    view = View(BuiltinProfile(codec, 16), codec, 1e6)
    shown = []
    for msg in can.LogReader(str(log)):
        view.feed(msg)
        # someone else's 29-bit frame on the same low bits, garbage to our codecs: not read
        view.feed(can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True, data=b"\xff" * 8))
        if view.state == "Enabled":
            shown.append(view.estimates.get("theta1_hat"))
    assert view.frames == 2 * summary.log_frames and view.refused == 0 and view.lost == 0
    assert view.state == "Disabled" and view.commanded == 0.0  # the safe stop, as the bus saw it
    last = [x for x in shown if x is not None][-1]
    assert last == pytest.approx(summary.theta1_hat, rel=1e-5)  # telemetry is float32
    assert any(line.startswith("estimates   x2hat") for line in view.lines())


@pytest.mark.parametrize("suffix", [".blf", ".mcap"])
def test_drive_monitor_plays_a_log_of_either_format_to_the_run_s_end(tmp_path: Path, suffix: str) -> None:
    if suffix == ".mcap":
        pytest.importorskip("mcap")
    log = tmp_path / f"t{suffix}"
    bus = can.Bus(interface="emulator")
    try:
        # 5 s of drive time: in lockstep a second of it takes about 60 ms of the clock the log
        # keeps (pure build), and on CI's compiled build so little that it gave one line
        with drive.Loop(bus, {"controller": {"k1": 7.0}}, log=log) as loop:
            loop.run(seconds=5.0)
    finally:
        bus.shutdown()
    summary = loop.summary()
    proc = subprocess.run(
        [sys.executable, "-m", "drive", "monitor", "--log", str(log), "--every", "0.02"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    periodic = [line for line in lines if line.split(" ", 1)[0].replace(".", "").isdigit()]
    stamps = [float(line.split(" ", 1)[0]) for line in periodic]
    assert len(stamps) >= 2 and stamps == sorted(stamps)  # a line each 20 ms of the log's own time
    assert "state       Disabled" in lines  # the safe stop, as the bus saw it
    assert f"bus         {summary.log_frames} frames, 0 refused, 0 samples lost" in proc.stdout
    theta1 = (
        next(line for line in lines if line.startswith("estimates")).split("theta1_hat ")[1].split(",")[0]
    )
    assert float(theta1) == pytest.approx(summary.theta1_hat, rel=1e-3)


def test_the_view_of_an_attacked_run_shows_the_forged_frames_refused(tmp_path: Path) -> None:
    """A frame that comes back after a later one interleaves with the drive's counters
    (the loop's stop: two senders); the view counts it refused and goes on."""
    log = tmp_path / "t.blf"
    bus = can.Bus(interface="emulator")
    try:
        with drive.Loop(bus, {"controller": {"k1": 7.0}}, log=log) as loop:
            loop.run(seconds=0.5)
    finally:
        bus.shutdown()
    codec = Codec()
    view = View(BuiltinProfile(codec, 16), codec, 1e6)
    feedback = [m for m in can.LogReader(str(log)) if m.arbitration_id == codec.feedback.frame_id]
    order = list(range(len(feedback)))
    for k in range(50, len(order) - 2, 50):  # every 50th pair swapped: a skipped one comes back
        order[k], order[k + 1] = order[k + 1], order[k]
    for k in order:
        view.feed(feedback[k])
    assert view.refused >= len(feedback) // 50 - 1
    last = codec.feedback.decode(feedback[-1].data).position * quantum(16)
    assert view.position == pytest.approx(last, abs=1e-9)  # the drive's own frames still shown


class _ListenOnly(can.BusABC):
    """Frames from a list; a send would fail the test."""

    def __init__(self, frames: list[can.Message]) -> None:
        self._frames = frames
        super().__init__(channel="listen-only")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._frames.pop(0) if self._frames else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise AssertionError(f"the monitor sent 0x{msg.arbitration_id:X}")


def test_the_monitor_sends_nothing() -> None:
    codec = Codec()
    frames = [
        can.Message(
            arbitration_id=codec.command.frame_id,
            is_extended_id=False,
            data=codec.command.encode((0.5, k & 0xF, k)),
            timestamp=k,
        )
        for k in range(50)
    ]
    bus = _ListenOnly(frames)
    view = View(BuiltinProfile(codec, 16), codec, 1e6)

    class Sink:
        text = ""

        def write(self, s: str) -> None:
            self.text += s

        def flush(self) -> None:
            pass

        def isatty(self) -> bool:
            return False

    sink = Sink()
    run_monitor(bus, view, seconds=0.3, every_s=0.05, out=sink)  # type: ignore[arg-type]
    assert view.frames == 50 and view.commanded == 0.5
    assert "commanded=0.5" in sink.text


def test_in_a_terminal_the_screen_is_redrawn_with_the_runs_state(
    emulator_process: Callable[..., Any], tmp_path: Path
) -> None:
    _, url = emulator_process(mode="realtime")
    log = tmp_path / "run.blf"
    bus = ["-i", "socketcand", "-c", url, *STATED]
    controller = subprocess.Popen(
        [sys.executable, "-m", "drive", "run", *bus, "--duration", "30", "--log", str(log)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_log(log, 20_000)  # the run is under way
        leader, follower = pty.openpty()
        monitor = subprocess.Popen(
            [sys.executable, "-m", "drive", "monitor", *bus, "--seconds", "1", "--every", "0.2"],
            stdout=follower,
            stderr=subprocess.PIPE,
        )
        os.close(follower)
        out = read_terminal(leader)
        monitor.wait(timeout=60)
    finally:
        controller.send_signal(signal.SIGINT)
        controller.wait(timeout=60)
    assert monitor.returncode == 0, monitor.stderr.read() if monitor.stderr else ""
    screens = out.decode().split(CLEAR)[1:]
    assert len(screens) >= 3  # redrawn in place
    last = screens[-1]
    assert "drive monitor: builtin drive, listening (sends nothing)" in last
    assert "state       Enabled" in last
    assert "theta1_hat" in last and "|r - y|" in last
    assert any(bar in last for bar in BARS)  # the small plots
    assert controller.returncode == 0  # the run went on, untouched, to its stop


def test_a_silent_bus_is_said_so_and_what_is_shown_is_that_old() -> None:
    """The server gone, python-can's client reads nothing and raises nothing: the view
    says how long nothing came, so stale values are not taken for live ones."""
    codec = Codec()
    view = View(BuiltinProfile(codec, 16), codec, 1e6)
    assert view.quiet(0.0) == "no frame heard yet"
    view.feed(
        can.Message(
            arbitration_id=codec.command.frame_id, data=codec.command.encode((0.5, 0, 0)), timestamp=100.0
        )
    )
    assert view.quiet(100.5) == ""
    assert "no frame for 3.0 s: what is shown is that old" in view.lines(103.0)[-1]
    assert view.line(103.0).endswith("(no frame for 3.0 s)")


@pytest.mark.parametrize(
    "profile",
    [{"profile": "odrive", "firmware": "0.6", "node_id": 3}, {"profile": "cia402", "node_id": 1}],
    ids=["odrive-0.6", "cia402"],
)
def test_the_view_decodes_each_profile_with_its_own_code(tmp_path: Path, profile: dict[str, Any]) -> None:
    log = tmp_path / "t.blf"
    cia = profile["profile"] == "cia402"
    bus = can.Bus(interface="emulator", torque_limit=1.0, rated_torque=1.0, **profile)
    settings = {**profile, "clock": "local" if cia else "drive", "controller": {"torque_limit": 1.0}}
    try:
        with drive.Loop(bus, settings, log=log) as loop:
            loop.run(seconds=0.5)
    finally:
        bus.shutdown()
    watched = drive.DriveSettings(**profile, rated_torque=1.0)
    view = View(watched.make_profile(watched.node_id), watched.codec, 1e6)
    states = set()
    for msg in can.LogReader(str(log)):
        view.feed(msg)
        states.add(view.state)
    assert {"Enabled", "Disabled"} <= states
    # it refuses what the loop refused (none, but where a stall of this host bunched the
    # arrivals an ODrive's positions are placed by: then the same ones)
    summary = loop.summary()
    assert (
        view.frames == summary.log_frames and view.refused == summary.repeated_frames + summary.invalid_frames
    )
    assert view.commanded == 0.0 and view.position is not None  # the safe stop's zero, seen on the bus
    assert view.applied is not None
    assert view.estimates == {}  # no built-in telemetry on a drive's bus
    assert "n/a: no built-in telemetry on this bus" in "\n".join(view.lines())
