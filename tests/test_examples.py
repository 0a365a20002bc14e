"""Each example controller file runs against the emulator started from its example file,
as the files' own comments say (one process each, joined through the emulator's server)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


@pytest.mark.parametrize(
    ("controller", "emulator", "axes"),
    [
        ("controller-odrive.yaml", "emulator-odrive.yaml", 1),
        ("controller-odrive-0.6.yaml", "emulator-odrive-0.6.yaml", 1),
        ("controller-cia402-two-axes.yaml", "emulator-cia402-two-axes.yaml", 2),
        ("controller-bldc.yaml", "emulator-bldc.yaml", 1),
        ("controller-mit.yaml", "emulator-mit.yaml", 1),
        ("controller-moteus.yaml", "emulator-moteus.yaml", 1),
    ],
)
def test_example_pair_runs(controller: str, emulator: str, axes: int, tmp_path: Path) -> None:
    config = yaml.safe_load((EXAMPLES / emulator).read_text())
    config["serve"]["port"] = 0  # any free port: tests run side by side
    config["bus"]["channel"] = f"examples-{tmp_path.name}"
    emulator_file = tmp_path / emulator
    emulator_file.write_text(yaml.safe_dump(config))
    # the comments of the controller file say how to join the emulator
    assert f"emulator run --config docs/examples/{emulator}" in (EXAMPLES / controller).read_text()
    emu = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--config", str(emulator_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("emulator: serving"), line
        url = line.split()[-1]
        interface = "remote" if url.startswith("ws://") else "socketcand"  # a CAN FD bus: python-can-remote's
        assert f"-i {interface} -c" in (EXAMPLES / controller).read_text()
        run = [sys.executable, "-m", "drive", "run", "--config", str(EXAMPLES / controller)]
        proc = subprocess.run(
            [*run, "-i", interface, "-c", url, "--duration", "1", "--json"],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,  # the example's log goes to runs/ here
        )
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["error"] is None and summary["stop_reason"] == "duration reached"
    ticks = round(yaml.safe_load((EXAMPLES / controller).read_text()).get("rate_hz", 1000))  # in 1 s
    assert summary["ticks"] + summary["periods_skipped"] == ticks  # a local clock skips a stall's periods
    assert len(summary.get("axes") or {"axis0": None}) == axes
    assert summary["log_frames"] > 2 * ticks * axes


def test_every_example_asks_for_the_real_time_scheduler() -> None:
    """Beside two busy processes, the BLDC pair without it overran 1,488 of 5,000 ticks and
    the moteus pair stopped 2 runs in 10; with it, 11 at most and none
    (scripts/examples_under_load.py)."""
    files = sorted(EXAMPLES.glob("*.yaml"))
    assert len(files) >= 14
    for path in files:
        realtime = yaml.safe_load(path.read_text()).get("realtime") or {}
        assert realtime.get("fifo_priority"), f"{path.name}: no realtime.fifo_priority"


@pytest.mark.parametrize(("plant", "reference"), [("coulomb", "sine"), ("hydraulic", "step-ramp")])
def test_the_demo_plays_the_plant_and_reference_asked_for(tmp_path: Path, plant: str, reference: str) -> None:
    out = tmp_path / "run"
    args = ["--lockstep", "--duration", "1", "--plant", plant, "--reference", reference, "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "drive", "demo", *args, "--json"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["stop_reason"] == "duration reached" and summary["ticks"] == 1000
    assert yaml.safe_load((out / "emulator.yaml").read_text())["plant"] == plant
    assert yaml.safe_load((out / "controller.yaml").read_text())["reference"] == {"type": reference}


def test_the_demo_names_its_bus_as_python_can_takes_it(tmp_path: Path) -> None:
    """``can.Bus(**bus)`` (and so ``python -m can.logger``) opens the bus the demo's settings
    name: host, port and channel, not a URL only ``drive`` reads."""
    from emulator.bus.hub import Hub
    from emulator.bus.server import SocketcandServer

    out = tmp_path / "run"
    args = ["--lockstep", "--duration", "0.2", "--out", str(out), "--json"]
    proc = subprocess.run(
        [sys.executable, "-m", "drive", "demo", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    bus = yaml.safe_load((out / "controller.yaml").read_text())["bus"]
    assert (bus["interface"], bus["host"], bus["channel"]) == ("socketcand", "127.0.0.1", "emulator")
    # the demo's emulator is gone; a server on the port it had stands in for it
    server = SocketcandServer(Hub(), bus["host"], bus["port"], channel=bus["channel"]).start()
    try:
        opened = can.Bus(**bus)
        opened.shutdown()
    finally:
        server.close()
    assert server.counts["accepted"] == 1


def test_a_demo_whose_plots_fail_still_gives_its_summary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An attacked run's log once made the plots raise, and the demo exited 2 with no summary."""
    import threading

    import drive.tuning.report
    from drive.demo import run_demo
    from drive.errors import ConfigError

    def broken(run_dir: Path) -> list[Path]:
        raise ConfigError(f"{run_dir}: cannot read the log")

    monkeypatch.setattr(drive.tuning.report, "make_report", broken)
    cpus = os.sched_getaffinity(0)
    summary = run_demo(0.2, True, "traffic.blf", tmp_path / "run", 3.0, threading.Event())
    # the lockstep demo's one CPU is given back (the suite's later real-time runs had one core)
    assert os.sched_getaffinity(0) == cpus
    assert summary.error is None and summary.ticks == 200
    assert summary.plots == f"no plots: ConfigError: {tmp_path / 'run'}: cannot read the log"
