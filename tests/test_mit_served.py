"""Three MIT-mode motors on one served bus, in real time, as users run them: ``emulator
run`` serving the bus, ``drive run`` through python-can's socketcand client.

The three share the master id, so their replies come one after another, each a round trip
that the served bus (two processes and TCP) makes close to a period on a shared host, and
a host held up now and then sends two frames to a motor before its reply comes.  Each
reply must still be placed at its own frame: before the replies were told apart by their
stamps and the torque they report, this run stopped at its second tick in most runs here
("the drive stopped applying its commands", or "applied torque is not ours").
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.test_several_buses import drive_run, emulator, served, serving

MIT = {"preset": "ak80-9", "reply_id": 0}
NODES = (1, 2, 3)
REALTIME = {"fifo_priority": 40}  # where permitted (else a note), as docs/examples set it


def test_three_mit_motors_on_one_served_bus_run_to_their_duration(tmp_path: Path) -> None:
    plant = {"plant": "coulomb", "inertia": 0.005, "coulomb": {"viscous": 0.01, "coulomb": 0.15}}
    settings = {
        "mode": "realtime",
        "rate_hz": 1000,
        "torque_limit": 18.0,
        "realtime": REALTIME,
        "buses": [served("arm", profile="mit", mit=MIT, axes=[{"node_id": n, **plant} for n in NODES])],
    }
    emu = emulator(tmp_path, settings, "--exit-with-parent")
    try:
        (url,) = serving(emu, 1)
        stated = {"bandwidth": 84.0, "k1": 84.0, "inertia": 0.005, "torque_limit": 2.0}
        reference = {"type": "sine", "params": {"amplitude": 1.0, "frequency": 0.5}}
        controller = {
            "profile": "mit",
            "mit": {**MIT, "torque_band": 0.9},
            "bus": {"interface": "socketcand", "channel": url},
            "rate_hz": 500,
            "clock": "local",
            "duration_s": 3.0,
            "realtime": REALTIME,
            "axes": [{"node_id": n, "controller": stated, "reference": reference} for n in NODES],
        }
        run = drive_run(tmp_path, controller)
    finally:
        emu.kill()
        emu.wait(timeout=30)
    assert run.stdout, run.stderr
    summary = json.loads(run.stdout)
    assert summary["stop_reason"] == "duration reached", summary["stop_reason"]
    assert summary["ticks"] + summary["periods_skipped"] == 1500
    assert summary["refused_by_message"] == {}  # every reply placed at a frame of its own
    for name, axis in summary["axes"].items():
        assert axis["rms_tracking_error"] < 0.01, name  # 1 rad amplitude: tracked, not just survived
