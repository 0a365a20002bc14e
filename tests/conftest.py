"""Fixtures: an emulator in its own process, and buses that must be shut down."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from drive.demo import Emulator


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
        assert url.startswith("ws://127.0.0.1:")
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


def run_cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout)
