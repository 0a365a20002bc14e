"""Fixtures: an emulator in its own process, and buses that must be shut down."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from drive.demo import Emulator
from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from drive.runtime.stats import RunSummary
from drive.settings.emulator import EmulatorSettings
from emulator.drives.node import DriveNode

# the motor the emulator plays unless told otherwise (the paper's inertia, its drive's torque
# limit): what a controller on any bus but the emulator's in-process ones must be told
EMULATED_MOTOR = {"inertia": 1.0, "torque_limit": 100.0}
STATED = ("--set", "controller.inertia=1.0", "--set", "controller.torque_limit=100.0")  # on a command line


@pytest.fixture
def emulator_process(tmp_path: Path) -> Iterator[Callable[..., tuple[Emulator, str]]]:
    """Start ``python -m emulator run`` serving on 127.0.0.1; always stopped afterwards."""
    started: list[Emulator] = []

    def start(**settings: Any) -> tuple[Emulator, str]:
        config = {
            "bus": {"interface": "virtual", "channel": f"test-{len(started)}-{tmp_path.name}"},
            "serve": {"host": "127.0.0.1", "port": 0},
            **settings,
        }
        path = tmp_path / f"emulator{len(started)}.yaml"
        path.write_text(yaml.safe_dump(config))
        emu = Emulator(path, tmp_path / f"emulator{len(started)}.log")
        started.append(emu)
        url = emu.wait_for("emulator: serving", timeout=30.0)
        assert url.startswith("socketcand://127.0.0.1:")
        return emu, url

    yield start
    for emu in started:
        emu.stop()
        assert emu.proc.returncode is not None


@pytest.fixture
def virtual_buses() -> Iterator[Callable[[str], can.BusABC]]:
    """In-process virtual buses, shut down after the test."""
    buses: list[can.BusABC] = []

    def make(channel: str) -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=channel)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


def run_against_nodes(
    make_bus: Callable[[str], can.BusABC],
    channel: str,
    nodes_settings: list[EmulatorSettings],
    overrides: dict[str, Any],
    prepare: Callable[[list[DriveNode]], None] | None = None,
) -> tuple[RunSummary, list[DriveNode]]:
    """Emulated drive nodes in threads on an in-process virtual bus, the controller against
    them in lockstep; ``overrides`` are the controller's settings."""
    nodes = [DriveNode(settings, make_bus(channel), Codec()) for settings in nodes_settings]
    if prepare is not None:
        prepare(nodes)
    threads = [threading.Thread(target=n.run, daemon=True) for n in nodes]
    for t in threads:
        t.start()
    try:
        summary = run_controller(
            None,
            {"feedback_wait_s": 5.0, "telemetry_every": 0, **overrides},
            {"interface": "virtual", "channel": channel},
            threading.Event(),
        )
    finally:
        for n in nodes:
            n.stop.set()
        for t in threads:
            t.join(timeout=5)
    return summary, nodes


def wait_for_log(path: Path, size: int, timeout: float = 30.0) -> None:
    """Until the traffic log at ``path`` holds ``size`` bytes: the run is under way (this
    waits for an event, it measures nothing)."""
    import time

    deadline = time.monotonic() + timeout
    while (not path.exists() or path.stat().st_size < size) and time.monotonic() < deadline:
        time.sleep(0.05)


def run_cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout)


def read_terminal(leader: int) -> bytes:
    """Everything written to a pseudo-terminal until the program on it ends (then the
    terminal closes); ``leader`` is closed after."""
    import os

    out = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closed: the program is done
            break
        if not chunk:
            break
        out += chunk
    os.close(leader)
    return out


def mit_motor(mit: dict[str, Any], **keys: Any) -> can.BusABC:
    """The emulated MIT-mode motor (id 1, ``mit:`` its firmware) on the in-process bus, in lockstep."""
    return can.Bus(
        interface="emulator", channel="default", mode="lockstep", profile="mit", node_id=1, mit=mit, **keys
    )


def lockstep_loop(
    bus_keys: dict[str, Any], settings: dict[str, Any], seconds: float, log: Path | None = None
) -> RunSummary:
    """``drive.Loop`` for ``seconds`` against the in-process emulator bus in lockstep (its
    keys ``bus_keys``); a safety fault's stop is told by the summary."""
    import drive as api
    from drive.errors import SafetyFault

    bus = can.Bus(interface="emulator", channel="default", mode="lockstep", **bus_keys)
    try:
        with api.Loop(bus, settings, log=log) as loop, contextlib.suppress(SafetyFault):
            loop.run(seconds=seconds)
    finally:
        bus.shutdown()
    return loop.summary()


def monitor_view(settings: dict[str, Any], log: Path) -> tuple[Any, str]:
    """``drive monitor``'s view fed a whole log under ``settings``, and its "drive says" line."""
    from drive.monitor import View
    from drive.settings.controller import DriveSettings
    from drive.settings.schema import from_mapping

    parsed = from_mapping(DriveSettings, dict(settings), "settings")
    view = View(parsed.make_profile(1), parsed.codec, 1e6)
    for msg in can.LogReader(str(log)):
        view.feed(msg)
    return view, next(line for line in view.lines() if line.startswith("drive says"))


def fault_from_before(
    make_bus: Callable[[], can.BusABC],
    settings: dict[str, Any],
    refused: str,
    after_refusal: Callable[[DriveNode], None] | None = None,
) -> None:
    """A drive latched in fault before this controller started (a run killed): without
    ``clear_faults`` the start-up is refused (``refused``, a regex), with it the run clears
    the fault and runs 0.3 s clean; ``after_refusal`` checks the node after the refusal."""
    import drive as api
    from drive.errors import SafetyFault
    from drive.protocol.states import FaultCode

    for clear in (False, True):
        bus = make_bus()
        try:
            node = bus.nodes[0]  # type: ignore[attr-defined]
            node._to_fault(FaultCode.INJECTED)
            if not clear:
                with pytest.raises(SafetyFault, match=refused):
                    api.Loop(bus, settings).__enter__()
                if after_refusal is not None:
                    after_refusal(node)
                continue
            with api.Loop(bus, {**settings, "clear_faults": True}) as loop:
                loop.run(seconds=0.3)
            summary = loop.summary()
            assert summary.error is None and summary.ticks == 300 and summary.invalid_frames == 0
        finally:
            bus.shutdown()
