"""``emulator run`` on several buses (``buses:``), a process per bus: each bus served and
answered on its own, one bus named twice refused, one bus's end the end of all."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import pytest
import yaml


def emulator(
    tmp_path: Path, settings: dict[str, object], *args: str, env: dict[str, str] | None = None
) -> subprocess.Popen[str]:
    config = tmp_path / "buses.yaml"
    config.write_text(yaml.safe_dump(settings))
    return subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--config", str(config), *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def drive_run(tmp_path: Path, controller: dict[str, Any]) -> subprocess.CompletedProcess[str]:
    """``drive run --json`` as users start it, on a settings file of ``controller``."""
    config = tmp_path / "controller.yaml"
    config.write_text(yaml.safe_dump(controller))
    return subprocess.run(
        [sys.executable, "-m", "drive", "run", "--config", str(config), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def served(channel: str, **more: object) -> dict[str, object]:
    return {"serve": {"host": "127.0.0.1", "port": 0, "channel": channel}, **more}


def serving(emu: subprocess.Popen[str], count: int) -> list[str]:
    """The URLs of the first ``count`` buses the emulator says it serves."""
    assert emu.stdout is not None
    urls = []
    while len(urls) < count:
        line = emu.stdout.readline()
        assert line, f"the emulator ended: {emu.stderr.read() if emu.stderr else ''}"
        if line.startswith("emulator: serving "):
            urls.append(line.split()[-1])
    return urls


def test_each_bus_is_served_apart_and_answers_its_own_clients(tmp_path: Path) -> None:
    settings = {
        "mode": "realtime",
        "buses": [served("front"), served("rear", profile="odrive", axes=[{"node_id": 1}, {"node_id": 2}])],
    }
    emu = emulator(tmp_path, settings, "--exit-with-parent")
    assert emu.stdout is not None and emu.stdin is not None
    try:
        urls = serving(emu, 2)
        heard = {}
        for url in urls:
            host, port = url.split("//")[1].split("/")[0].rsplit(":", 1)
            channel = url.rsplit("/", 1)[1]
            with can.Bus(interface="socketcand", channel=channel, host=host, port=int(port)) as bus:
                ids = set()
                while len(ids) < 2:  # the drives' own frames, on their own bus
                    msg = bus.recv(5.0)
                    assert msg is not None, f"nothing heard on {url}"
                    ids.add(msg.arbitration_id)
                heard[channel] = ids
        emu.stdin.close()  # the parent's end: every bus ends
        out = emu.stdout.read()
        emu.wait(timeout=30)
    finally:
        emu.kill()
    assert emu.returncode == 0
    report = json.loads(out.strip().splitlines()[-1].removeprefix("emulator: "))
    assert [b["index"] for b in report["buses"]] == [0, 1] and {b["exit"] for b in report["buses"]} == {0}
    assert sorted(report["buses"][1]["axes"]) == ["node1", "node2"]  # two ODrives on the rear bus
    # ODrive node 1 and 2 speak on 0x01x and 0x02x (CANSimple); the built-in drive does not
    assert {i >> 5 for i in heard["rear"]} <= {1, 2} and not {i >> 5 for i in heard["front"]} & {1, 2}


def test_a_parent_killed_once_its_buses_serve_leaves_no_settings_files(tmp_path: Path) -> None:
    """Each bus's settings file is gone once its process has read it, before its URL is said:
    ``kill -9`` of ``emulator run`` then leaves nothing in the temporary directory."""
    temp = tmp_path / "temp"
    temp.mkdir()
    settings = {"mode": "realtime", "buses": [served("front"), served("rear")]}
    emu = emulator(tmp_path, settings, env={**os.environ, "TMPDIR": str(temp)})
    try:
        serving(emu, 2)
        left = sorted(p.name for p in temp.rglob("*"))
    finally:
        emu.kill()  # its buses see their stdin close and end
        emu.wait(timeout=30)
    assert left == []


@pytest.mark.parametrize(
    ("buses", "said"),
    [
        (
            [
                {"bus": {"interface": "virtual", "channel": "x"}},
                {"bus": {"interface": "virtual", "channel": "x"}},
            ],
            "buses[1]: names bus virtual x, as buses[0] does: one bus twice",
        ),
        (
            [served("a"), {"serve": {"host": "127.0.0.1", "port": 0}, "inertia": -1.0}],
            "buses[1]",
        ),
        ([], "buses: expected a list of buses' settings"),
    ],
)
def test_a_bus_named_twice_or_a_bad_entry_is_refused_in_one_line(
    tmp_path: Path, buses: list[object], said: str
) -> None:
    emu = emulator(tmp_path, {"buses": buses})
    out, err = emu.communicate(timeout=60)
    assert emu.returncode == 2 and said in err and len(err.strip().splitlines()) == 1, err
    assert "serving" not in out  # refused before any bus started


def test_one_bus_that_cannot_start_ends_every_bus(tmp_path: Path) -> None:
    """The rear bus's port is taken: it exits 2 at once (a setting that cannot be served),
    and the front bus, which came up, is ended with it; the run's exit code is the failed
    bus's."""
    taken = socket.create_server(("127.0.0.1", 0))
    try:
        port = taken.getsockname()[1]
        rear = {"serve": {"host": "127.0.0.1", "port": port, "channel": "rear"}}
        emu = emulator(tmp_path, {"mode": "realtime", "buses": [served("front"), rear]})
        out, err = emu.communicate(timeout=60)
    finally:
        taken.close()
    assert emu.returncode == 2, err
    assert f"port {port} on 127.0.0.1 is already in use" in err
    report = json.loads(out.strip().splitlines()[-1].removeprefix("emulator: "))
    assert [b["exit"] for b in report["buses"]] == [0, 2], report


def test_the_command_lines_bus_is_refused_beside_buses(tmp_path: Path) -> None:
    emu = emulator(tmp_path, {"buses": [served("a")]}, "-i", "virtual", "-c", "x")
    _, err = emu.communicate(timeout=60)
    assert emu.returncode == 2 and "buses: each names its own bus" in err, err


def served_pair_run(tmp_path: Path, flood_rear: bool = False) -> tuple[dict[str, Any], dict[int, set[int]]]:
    """As users run them: ``emulator run`` serving two buses (a process each), and one
    ``drive run`` over both, through python-can's socketcand client (one select on the two
    sessions' sockets): its summary, and the ids of each channel of its log.
    ``flood_rear``: 2.5 s after the controller starts (once it runs), a client of the rear
    bus floods it with id 0x000."""
    from scripts.bus_flood import flood, session

    settings = {
        "mode": "realtime",
        "buses": [served("front"), served("rear", profile="odrive", axes=[{"node_id": 1}, {"node_id": 2}])],
    }
    emu = emulator(tmp_path, settings, "--exit-with-parent")
    assert emu.stdout is not None and emu.stdin is not None
    stop = threading.Event()
    try:
        urls = serving(emu, 2)
        front, rear = sorted(urls, key=lambda u: not u.endswith("/front"))
        if flood_rear:  # a session opened when it floods: one that read nothing till then is dropped

            def flooder() -> None:
                sock = session(int(rear.rsplit(":", 1)[1].split("/")[0]), "rear")
                flood(sock, 0x000, 40_000.0, 400, time.monotonic() + 10.0, stop)  # 5 x the wire's

            threading.Timer(2.5, flooder).start()
        stated = {"inertia": 1.0, "torque_limit": 100.0}  # the emulator's defaults
        controller = {
            "duration_s": 5.0 if flood_rear else 1.5,
            "controller": stated,
            "log": {"file": str(tmp_path / "run.blf")},
            "buses": [
                {"name": "front", "bus": {"interface": "socketcand", "channel": front}},
                {
                    "name": "rear",
                    "bus": {"interface": "socketcand", "channel": rear},
                    "profile": "odrive",
                    "telemetry_every": 0,
                    "axes": [{"node_id": n, "controller": stated} for n in (1, 2)],
                },
            ],
        }
        run = drive_run(tmp_path, controller)
    finally:
        stop.set()
        emu.kill()
        emu.wait(timeout=30)
    assert run.returncode in (0, 1) and run.stdout, run.stderr
    ids: dict[int, set[int]] = {}
    with can.LogReader(str(tmp_path / "run.blf")) as reader:
        for msg in reader:
            ids.setdefault(int(msg.channel), set()).add(msg.arbitration_id)
    return json.loads(run.stdout), ids


def test_one_controller_runs_the_axes_of_both_served_buses_in_real_time(tmp_path: Path) -> None:
    summary, ids = served_pair_run(tmp_path)
    assert summary["stop_reason"] == "duration reached", summary["stop_reason"]
    assert summary["zero_torque"].startswith("zero torque delivered and acknowledged"), summary["zero_torque"]
    assert set(summary["axes"]) == {"front.node0", "rear.node1", "rear.node2"}
    for name, axis in summary["axes"].items():
        assert axis["last_sample"] >= 1400 and axis["samples_lost"] < 0.05 * axis["last_sample"], (name, axis)
    # each bus's frames on its own channel of the one log: ODrive nodes 1 and 2 on the rear's
    assert {i >> 5 for i in ids[1]} == {1, 2} and not {i >> 5 for i in ids[0]} & {1, 2}, ids


def test_a_flood_on_one_bus_stops_every_bus_and_names_it(tmp_path: Path) -> None:
    summary, _ = served_pair_run(tmp_path, flood_rear=True)
    error = summary["error"]
    assert error is not None and "no valid encoder feedback" in error and "rear.node" in error, error
    assert "front" not in error, error
    # who had the bus, where the flood took all of it since the rear's last position (on a
    # loaded machine, the flooder's thread may let a frame through now and then)
    assert "saturated" not in error or ("saturated by id 0x000" in error and "(rear)" in error), error
    assert summary["ticks"] < 4500, summary["ticks"]  # stopped, not at the duration
    # the front bus's drive took its zero and said so
    assert "front.node0" not in summary["zero_torque"].split(" by ")[-1], summary["zero_torque"]
