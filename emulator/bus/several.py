"""``emulator run`` on several buses: a settings file with ``buses:``, a process per bus.

Each entry of ``buses`` is a single bus's settings (its ``serve:`` or ``bus:``, its profile,
its ``axes``), laid over the file's other keys, which every bus shares.  Each bus runs as
an ``emulator run`` of its own, so that its drives and its served bus keep their own
interpreter, whatever another bus's clients do; this process starts them, passes on what
they say, and ends them all when one ends (its duration, an error) or when it is told to.

What it prints: each bus's lines as that bus says them, a served bus's ``emulator:
serving URL`` unchanged (in the order the buses come up) and the others prefixed with the
bus (``emulator: bus 1: ...``); at the end, ``emulator: {"watchdog_faults": N, "buses":
[...]}``, each bus's report (``index``, its place in ``buses``; ``exit``, its process's exit code).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import yaml

from drive.errors import ConfigError
from drive.settings.emulator import EmulatorSettings
from drive.settings.loader import load, merged


def bus_settings(path: str, data: dict[str, Any], overrides: dict[str, Any]) -> list[dict[str, Any]]:
    """Each bus's mapping (the shared keys, its entry, the command line's over both),
    checked as a single bus's file is; raises ConfigError naming the entry and the key."""
    entries = data.get("buses")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: buses: expected a list of buses' settings, got {entries!r}")
    shared = {k: v for k, v in data.items() if k != "buses"}
    out: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ConfigError(f"{path}: buses[{i}]: expected a mapping of a bus's settings, got {entry!r}")
        mapping = merged(merged(shared, entry), overrides)
        settings = load(EmulatorSettings, None, where=f"{path}: buses[{i}]", data=mapping)
        which = _identity(settings)
        if which in seen:
            twice = f"names {which}, as buses[{seen[which]}] does: one bus twice"
            raise ConfigError(f"{path}: buses[{i}]: {twice}")
        seen[which] = i
        out.append(mapping)
    return out


def _identity(s: EmulatorSettings) -> str:
    """How two entries would name one bus: a served port (any free one never collides), or
    a bus's interface and channel."""
    if s.serve is not None:
        return f"the served port {s.serve.host}:{s.serve.port}" if s.serve.port else f"served bus #{id(s)}"
    return f"bus {s.bus.get('interface')} {s.bus.get('channel')}"


class _Bus:
    """One bus's ``emulator run``, and what it said; :meth:`start` relays it."""

    def __init__(self, index: int, config: Path, out: threading.Event, lock: threading.Lock) -> None:
        self.index = index
        self.report: dict[str, Any] | None = None
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "emulator", "run", "--config", str(config), "--exit-with-parent"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.stdin: IO[str] = self.proc.stdin
        self._lock = lock
        self._ended = out
        self.heard = False  # its first line, or its end: it has read its settings file
        self._heard: Callable[[], None] = lambda: None
        self.thread = threading.Thread(target=self._relay, args=(self.proc.stdout,), daemon=True)

    def start(self, heard: Callable[[], None]) -> None:
        """Relay what it says; ``heard`` is called (under the lock) once it said its first line."""
        self._heard = heard
        self.thread.start()

    def _first(self) -> None:
        if not self.heard:
            self.heard = True
            self._heard()

    def _relay(self, stdout: IO[str]) -> None:
        for line in stdout:
            text = line.rstrip("\n")
            body = text.removeprefix("emulator: ")
            with self._lock:
                self._first()
                if body.startswith("{"):
                    with contextlib.suppress(ValueError):
                        self.report = json.loads(body)
                        continue
                said = text if body.startswith("serving ") else f"emulator: bus {self.index}: {body}"
                print(said, flush=True)
        with self._lock:
            self._first()
        self._ended.set()

    def end(self) -> None:
        with contextlib.suppress(OSError):
            self.stdin.close()  # its parent's end, as it takes it (--exit-with-parent)


def run_several(path: str, mappings: list[dict[str, Any]], stop: threading.Event) -> int:
    """Every bus until one ends or ``stop`` is set; prints the buses' reports."""
    ended, lock = threading.Event(), threading.Lock()
    buses: list[_Bus] = []
    # each bus's settings file is removed once every process has read its own (it says its
    # first line then), before any URL is passed on: a parent killed then (SIGKILL) leaves none
    tmp = tempfile.mkdtemp(prefix="emulator-buses-")

    def heard() -> None:
        if all(bus.heard for bus in buses):
            shutil.rmtree(tmp, ignore_errors=True)

    try:
        for i, mapping in enumerate(mappings):
            config = Path(tmp) / f"bus{i}.yaml"
            config.write_text(yaml.safe_dump(mapping, sort_keys=False))
            buses.append(_Bus(i, config, ended, lock))
        for bus in buses:  # once all are in the list that ``heard`` looks at
            bus.start(heard)
        while not (ended.wait(0.25) or stop.is_set()):
            pass
    finally:
        for bus in buses:
            bus.end()
        for bus in buses:
            try:
                bus.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                bus.proc.kill()
                bus.proc.wait()
            if bus.thread.is_alive():
                bus.thread.join(timeout=5)
        shutil.rmtree(tmp, ignore_errors=True)
    reports = [
        {"index": b.index, "exit": b.proc.returncode, **(b.report or {"error": "it printed no report"})}
        for b in buses
    ]
    faults = sum(int(r.get("watchdog_faults", 0)) for r in reports)
    print("emulator: " + json.dumps({"watchdog_faults": faults, "buses": reports}), flush=True)
    return max((b.proc.returncode for b in buses), default=0)
