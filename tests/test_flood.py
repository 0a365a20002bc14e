"""Floods through the emulator's server against the real-time demo pair, each case a
process of its own as an attacker's is (``scripts/bus_flood.py`` prints the figures)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scripts.bus_flood import CASES, run

ROOT = Path(__file__).resolve().parents[1]


def fifo_granted() -> bool:
    """Whether this process may ask for SCHED_FIFO (asked and given back at once)."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, PermissionError, OSError):
        return False
    os.sched_setscheduler(0, before[0], before[1])
    return True


@pytest.mark.skipif(not fifo_granted(), reason="SCHED_FIFO is not granted here (see scripts/bus_flood.py)")
def test_fifteen_flooders_leave_the_drive_on_its_clock_and_the_run_to_its_duration() -> None:
    """It used to end on the drive's watchdog in about half its runs: the drive and the
    server shared an interpreter, and a turn of the server read every flooder before the
    controller's frame.  Now the drive has a process of its own and a turn reads the
    senders with nothing waiting for the wire first; the controller and the emulator run at
    SCHED_FIFO, as on a real-time host, and the 15 flooders do not."""
    name = "15 clients at 19,000 frames/s on 0x7FF"
    said = subprocess.run(  # as a user runs it: the controller in a process of its own
        [sys.executable, "-m", "scripts.bus_flood", "--case", name, "--seconds", "2", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert said.returncode == 0, said.stderr[-2000:]
    row = json.loads(said.stdout.strip().splitlines()[-1])
    assert row["ended"] == "duration reached" and row["ticks"] == 2000, row
    assert row["drive_max_late_ms"] < 50.0 and row["controller_refused"] == 0, row
    assert row["server"]["dropped_slow"] <= CASES[name]["clients"], row  # the flooders alone


def test_a_flood_of_a_higher_id_leaves_the_run_and_every_other_client_alone(tmp_path: Path) -> None:
    """It once knocked every client off the server, the controller included (the server
    copied a whole read into every client's queue before sending anything)."""
    case = "one write of 1,400 frames on 0x7FF"
    out = run(CASES[case], 2.0, tmp_path)
    summary, server = out["summary"], out["emulator"]["server"]
    assert summary.error is None and summary.ticks == 2000, summary.error
    assert out["controller"] is not None and out["controller"]["refused"] == 0
    # the flooders, which read nothing, may be dropped as slow readers: they alone
    assert server["dropped_slow"] <= CASES[case]["clients"]
    assert "does not read" not in summary.stop_reason


def test_a_flood_of_id_0_starves_the_bus_and_the_controller_says_so(tmp_path: Path) -> None:
    out = run(CASES["a flood on 0x000 at 19,000 frames/s"], 2.0, tmp_path)
    error = out["summary"].error
    assert error is not None and "the bus is saturated by id 0x000" in error, error
    assert "the drive, a gateway or the bus held them" not in error
