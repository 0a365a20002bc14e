"""Enable every drive, and stop them all safely whatever ended the run."""

from __future__ import annotations

import contextlib
import time

from drive.errors import SafetyFault
from drive.runtime.loop import ControlLoop
from drive.runtime.port import BusFault


def enable(loop: ControlLoop, timeout_s: float) -> None:
    """Bring every drive to torque control and wait until each says so; then the run starts."""
    for axis in loop.axes:
        axis.state = ""
        for arb, data in axis.profile.startup():
            loop.port.send(arb, data)
    deadline = time.monotonic() + timeout_s
    while not all(axis.state == "Enabled" for axis in loop.axes):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            late = [a.name for a in loop.axes if a.state != "Enabled"]
            raise SafetyFault(
                f"the drive did not report Enabled within {timeout_s:g} s"
                + (f" ({', '.join(late)})" if len(loop.axes) > 1 else "")
            )
        loop.receive(remaining)
    loop.supervisor.running = True
    for axis in loop.axes:  # the newest position so far is the run's first
        if axis.pending is not None:
            loop.observe(axis, axis.pending)
            axis.pending = None


def safe_stop(loop: ControlLoop, acknowledge_s: float = 0.2) -> str:
    """Zero torque, then disable, every axis; then log the drives' answers until each
    reports Disabled (or Fault), for at most ``acknowledge_s``.  Best effort: a dead bus
    cannot take them.  Returns a note if the stop could not be delivered."""
    loop.supervisor.running = False
    try:
        for axis in loop.axes:
            for arb, data in axis.profile.shutdown():
                loop.port.send(arb, data)
            axis.state = ""
        deadline = time.monotonic() + acknowledge_s
        while (
            not all(axis.state in ("Disabled", "Fault") for axis in loop.axes) and time.monotonic() < deadline
        ):
            with contextlib.suppress(SafetyFault):
                loop.receive(max(0.0, deadline - time.monotonic()))
        with contextlib.suppress(SafetyFault):  # what the drive sent with its answer, for the log
            loop.drain()
    except BusFault as exc:
        return f"zero torque not delivered: {exc}"
    return ""
