"""Controller reactions to injected faults, signals and a dead bus."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.reference import Constant
from drive.errors import SafetyFault
from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from scripts.fault_campaign import run_scenario
from tests.conftest import STATED, wait_for_log


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("campaign")


@pytest.fixture(scope="module")
def clean_row(campaign_dir: Path) -> dict[str, Any]:
    return run_scenario("none", 1.5, campaign_dir, "safety-clean")


@pytest.mark.parametrize("fault", ["bad CRC (5 % of feedback)", "stale counter (5 %)", "duplicated (5 %)"])
def test_bad_frames_are_refused_counted_and_never_used(
    fault: str, campaign_dir: Path, clean_row: dict[str, Any]
) -> None:
    row = run_scenario(fault, 1.5, campaign_dir, f"safety-{fault[:3]}")
    assert row["outcome"] == "ran to the end"
    assert row["frames_refused_or_missed"] == row["injected"] > 10
    assert row["frames_lost_from_log"] == 0
    assert clean_row["frames_refused_or_missed"] == 0
    # never used: the estimates equal those of the clean run, to the last bit
    assert (row["theta1_hat"], row["theta2_hat"]) == (clean_row["theta1_hat"], clean_row["theta2_hat"])


def test_lost_feedback_is_bridged_in_drive_time(campaign_dir: Path, clean_row: dict[str, Any]) -> None:
    row = run_scenario("dropped (2 %)", 1.5, campaign_dir, "safety-drop")
    assert row["outcome"] == "ran to the end"
    assert row["frames_refused_or_missed"] == row["injected"] > 5  # each loss is a sample bridged
    assert row["frames_lost_from_log"] == 0
    # 1.5 s is still the transient (th2hat far from its final value): close, not equal
    assert row["theta2_hat"] == pytest.approx(clean_row["theta2_hat"], rel=0.05)


@pytest.mark.parametrize(
    ("fault", "reason", "within"),
    [
        ("bus silence 0.5 s", "no valid encoder feedback for 5", 50 + 10),  # timeout, then a status
        ("encoder glitch 20000 counts", "encoder jumped by 1.918 rad in 1 sample", 0),
        ("drive fault", "the drive reports a fault: Injected", 0),
        ("delayed 3 samples", "the drive reports a fault: Watchdog", 100),  # every answer stale
    ],
)
def test_faults_end_in_a_bounded_safe_stop(fault: str, reason: str, within: int, campaign_dir: Path) -> None:
    row = run_scenario(fault, 1.5, campaign_dir, f"safety-stop-{fault[:4]}")
    assert row["outcome"] == "safe stop"
    assert reason in row["reason"]
    assert row["samples_to_safe_state"] is not None and row["samples_to_safe_state"] <= within
    assert row["last_applied_torque"] == 0.0
    assert row["final_drive_state"] in ("Disabled", "Fault")
    assert row["frames_lost_from_log"] == 0


def test_drive_saturation_is_reported(campaign_dir: Path) -> None:
    row = run_scenario("torque saturation at 2 N m", 1.0, campaign_dir, "safety-sat")
    assert row["detected"]
    assert "the drive applied 2 N m" in row["reason"]


def test_diverging_observer_is_a_safety_fault() -> None:
    # a stalled rotor: the position never moves while the command saturates
    ctrl = AdaptiveController(ControllerConfig(theta_bound=50.0), Constant(1.0))
    with pytest.raises(SafetyFault, match="observer diverging"):
        for _ in range(200_000):
            ctrl.step(0.0)
    assert ctrl.tick < 200_000


def _start_emulator(tmp_path: Path, mode: str = "realtime") -> tuple[subprocess.Popen[str], str]:
    config = tmp_path / "emu.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "bus": {"interface": "virtual", "channel": f"sig-{tmp_path.name}"},
                "serve": {"host": "127.0.0.1", "port": 0},
                "mode": mode,
                "watchdog_ms": 500.0,
            }
        )
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--config", str(config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("emulator: serving"), line
    return proc, line.split()[-1]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT])
def test_signal_leaves_zero_torque_and_disable_on_the_bus(sig: int, tmp_path: Path) -> None:
    emu, url = _start_emulator(tmp_path)
    log = tmp_path / "traffic.log"
    try:
        ctrl = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "drive",
                "run",
                "-i",
                "socketcand",
                "-c",
                url,
                "--log",
                str(log),
                "--json",
                *STATED,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_for_log(log, 20_000)
        ctrl.send_signal(sig)
        out, err = ctrl.communicate(timeout=30)
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    assert ctrl.returncode == 0, err
    codec = Codec()
    frames = list(can.LogReader(str(log)))
    ours = [m for m in frames if not m.is_rx]
    assert codec.command.decode(ours[-2].data).torque == 0.0
    assert codec.decode(ours[-1].arbitration_id, ours[-1].data).command == "Disable"  # type: ignore[union-attr]
    assert '"stop_reason": "stopped"' in out
    import json

    assert json.loads(out.strip().splitlines()[-1])["log_frames"] == len(frames)  # the log is complete


def test_emulator_killed_mid_run_stops_safely_and_loses_no_frame(tmp_path: Path) -> None:
    emu, url = _start_emulator(tmp_path)
    log = tmp_path / "traffic.blf"
    ctrl = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "drive",
            "run",
            "-i",
            "socketcand",
            "-c",
            url,
            "--log",
            str(log),
            "--json",
            *STATED,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_log(log, 20_000)
        emu.kill()
        out, err = ctrl.communicate(timeout=30)
    finally:
        emu.kill()
        emu.wait(timeout=10)
    assert ctrl.returncode == 1, err
    assert "drive: error:" in err and ("bus" in err or "feedback" in err), err
    import json

    assert out.strip(), err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["log_frames"] == len(list(can.LogReader(str(log)))) > 100


def test_bus_that_cannot_open_is_a_clear_error(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "drive",
            "run",
            "-i",
            "socketcand",
            "-c",
            "socketcand://127.0.0.1:9/emulator",
            "--duration",
            "1",
            *STATED,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "drive: error: CAN bus (interface socketcand, channel emulator): nothing answers on 127.0.0.1:9 "
        "(Connection refused)"
    )


def run_in_thread(fn: Callable[[], Any]) -> threading.Thread:
    t = threading.Thread(target=fn, daemon=True)
    t.start()
    return t


def test_feedback_timeout_message(tmp_path: Path) -> None:
    # a bus where nobody answers: the enable request times out with a clear reason
    summary = run_controller(
        None,
        {"duration_s": 1.0, "enable_timeout_s": 0.2},
        {"interface": "virtual", "channel": "nobody-home"},
        threading.Event(),
    )
    assert summary.error == "the drive did not report Enabled within 0.2 s"


def test_rotating_log_keeps_every_frame(tmp_path: Path) -> None:
    from drive.runtime.traffic_log import TrafficLog

    base = tmp_path / "rot.asc"
    log = TrafficLog(base, max_bytes=4000)
    sent = [
        can.Message(
            timestamp=1000.0 + i * 1e-3,
            arbitration_id=0x102,
            data=i.to_bytes(4, "little") * 2,
            is_extended_id=False,
        )
        for i in range(2000)
    ]
    for msg in sent:
        log(msg)
    log.close()
    files = sorted(tmp_path.glob("rot*.asc"))
    assert len(files) > 5  # it did rotate
    back = [m for f in files for m in can.LogReader(str(f))]
    assert sorted(bytes(m.data) for m in back) == sorted(bytes(m.data) for m in sent)


def test_feedback_that_came_while_the_host_stopped_the_controller_is_not_silence() -> None:
    """The host stops the controller for the whole feedback timeout (a recv that returns
    nothing until the deadline), while the feedback is already queued: the run goes on."""
    import time

    from drive.core.controller import AdaptiveController
    from drive.protocol.codec import Codec
    from drive.protocol.profiles.builtin import BuiltinProfile
    from drive.runtime.app import run_loop
    from drive.runtime.axis import Axis
    from drive.runtime.run import Run, make_loop
    from drive.settings.controller import load_settings
    from scripts.bench_loop import InstantDrive

    class StoppedOnce(InstantDrive):
        stopped = False

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            if self.k == 100 and timeout and not self.stopped:
                self.stopped = True
                time.sleep(timeout)  # away until past the deadline; the frame waits meanwhile
                return None, False
            return super()._recv_internal(timeout)

    codec = Codec()
    settings = load_settings(None, {"duration_s": 0.2, "telemetry_every": 0})
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    bus = StoppedOnce(codec)
    try:
        summary = run_loop(
            Run(settings, make_loop(settings, bus, [Axis(BuiltinProfile(codec, 16), ctrl)], codec.telemetry))
        )
    finally:
        bus.shutdown()
    assert bus.stopped
    assert summary.error is None, summary.error
    assert summary.ticks == 200
