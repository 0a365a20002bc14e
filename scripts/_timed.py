"""A ``drive.Loop`` run timed as its user meets it: the whole ``run()``, wall time."""

from __future__ import annotations

import time
from typing import Any

import can

import drive as api


def timed_run(buses: list[can.BusABC], settings: dict[str, Any]) -> tuple[api.RunSummary, float]:
    """One loop over ``buses`` (one bus, or several for ``settings``'s ``buses:``) run to its
    duration, the buses shut down after: its summary, and the seconds ``run()`` took."""
    try:
        with api.Loop(buses[0] if len(buses) == 1 else buses, settings) as loop:
            started = time.perf_counter()
            loop.run()
            took = time.perf_counter() - started
    finally:
        for bus in buses:
            bus.shutdown()
    return loop.summary(), took
