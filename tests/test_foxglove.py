"""The live view: a run served over the Foxglove WebSocket protocol, to Foxglove's own client
(``@foxglove/ws-protocol`` under node, tests/foxglove/), a client that stops reading, and a
port already taken."""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import drive
from drive.base.bus import open_bus
from tests.conftest import EMULATED_MOTOR, run_cli

pytest.importorskip("foxglove")

CLIENT = Path(__file__).parent / "foxglove"
HAS_NODE = (
    shutil.which("node") is not None and (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir()
)
needs_node = pytest.mark.skipif(not HAS_NODE, reason="node and tests/foxglove/node_modules (npm ci there)")
# a real-time run with a client decoding 4,400 messages a second: seconds of both cores,
# which made the real-time tests run beside them miss their drives' watchdogs
live = pytest.mark.live


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def subscribe(port: int, seconds: float, *flags: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ["node", str(CLIENT / "subscribe.mjs"), f"ws://127.0.0.1:{port}", str(seconds), *flags],
        stdout=subprocess.PIPE,
        text=True,
    )


def heard(client: subprocess.Popen[str]) -> dict[str, Any]:
    out, _ = client.communicate(timeout=60)
    return dict(json.loads(out))


class LiveRun:
    """``seconds`` of a real-time run against the emulator's process (its ``url``), served
    live on ``port``, on a thread; :meth:`join` gives its summary."""

    def __init__(self, url: str, port: int, seconds: float, controller: dict[str, Any] | None = None) -> None:
        self.bus = open_bus({"interface": "socketcand", "channel": url})
        # the view at the normal priority: the test asks for every tick, on a machine whose
        # client and the run keep both cores busy, where an idle-class view falls behind
        settings = {"controller": {**EMULATED_MOTOR, **(controller or {})}, "log": {"foxglove_idle": False}}
        self.loop = drive.Loop(self.bus, settings, foxglove=f"127.0.0.1:{port}")
        self.started = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(seconds,))
        self.thread.start()
        assert self.started.wait(30)

    def _run(self, seconds: float) -> None:
        try:
            with self.loop as loop:
                self.started.set()
                loop.run(seconds=seconds)
        finally:
            self.bus.shutdown()

    def join(self) -> Any:
        self.thread.join(60)
        assert not self.thread.is_alive()
        return self.loop.summary()


@live
@needs_node
def test_foxglove_s_own_client_receives_every_tick_beside_one_that_stopped_reading(
    emulator_process: Callable[..., Any],
) -> None:
    """One run for both (each real-time run with a client loads both cores for seconds):
    a client that subscribes and then reads nothing, and one that reads every tick."""
    _, url = emulator_process(mode="realtime", plant="lugre")
    port = free_port()
    run = LiveRun(url, port, 3.0, {"terms": {"load": True}})
    stalled = subscribe(port, 2.5, "--stall")
    client = subscribe(port, 1.5)
    got = heard(client)
    heard(stalled)
    summary = run.join()
    assert summary.error is None and summary.ticks == 3000  # the stalled client cost the run nothing
    assert summary.stop_reason == "duration reached"
    live = run.loop._run.live
    assert live is not None and live.proc.returncode == 0  # the view's process ended as asked
    topics = got["topics"]
    assert set(topics) == {"/can", "/loop", "/axis/axis0", "/axis/axis0/state"}
    assert got["badJson"] == 0
    for entry in topics.values():
        assert (entry["encoding"], entry["schemaEncoding"]) == ("json", "jsonschema")
        assert json.loads(entry["schema"])["type"] == "object"
    loop = topics["/loop"]
    span = loop["last"]["tick"] - loop["first"]["tick"] + 1
    assert span >= 500  # a second or more of the run's ticks, seen live
    assert loop["count"] == span  # every tick between the first and the last: none dropped
    assert loop["lastLogTime"] > loop["firstLogTime"]  # stamped with the tick's time, in order
    axis = topics["/axis/axis0"]
    assert axis["count"] >= 0.95 * loop["count"]
    assert set(axis["last"]) >= {"position", "reference", "error", "command", "applied", "speed", "theta1"}
    assert set(axis["last"]["terms"]) == {"load"}
    assert topics["/axis/axis0/state"]["last"]["state"] == "Enabled"  # said again each second
    assert topics["/can"]["count"] >= 2 * loop["count"]  # a position and a command a tick, at least


def test_a_port_already_taken_is_one_line_and_exit_2(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = run_cli("-m", "drive", "run", "-i", "virtual", "-c", "x", "--foxglove", f"127.0.0.1:{port}")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    said = rf"drive: error: foxglove: cannot serve on 127.0.0.1:{port}: .*Address already in use.*"
    assert re.fullmatch(said, lines[0]), lines[0]


def test_the_live_view_serves_on_loopback_unless_another_host_is_named() -> None:
    from drive.cli import build_parser

    args = build_parser().parse_args(["run", "--foxglove"])
    assert args.foxglove == "127.0.0.1:8765"
    from drive.settings.address import parse_address
    from drive.settings.emulator import is_loopback

    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000) and not is_loopback("0.0.0.0")
    assert parse_address(":9000") == ("127.0.0.1", 9000) and is_loopback("::1")


def test_the_layout_in_docs_is_the_script_s_and_plots_only_fields_the_channels_have() -> None:
    from drive.runtime.channels import AxisSpec, Channels
    from scripts.foxglove_layout import OUT, layout

    text = layout(["axis0"])
    assert OUT.read_text() == text  # python -m scripts.foxglove_layout writes it
    schemas = Channels([AxisSpec("axis0")], 0.001, 0, lambda i: "").schemas()
    paths = re.findall(r'"value": "([^"]+)"', text)
    assert len(paths) >= 12
    for path in paths:
        topic, field = path.rsplit(".", 1)
        assert field in schemas[topic]["properties"], path
