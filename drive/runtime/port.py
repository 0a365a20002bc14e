"""Frames to and from the bus, each logged; any backend failure becomes one :class:`BusFault`."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from drive.errors import DriveError


class BusFault(DriveError):
    """The bus failed (python-can operation error, server gone)."""


class Port:
    """The loop's only door to the bus.

    ``log`` gets every frame sent and received, in that order; ``name`` names an id in
    error messages.  :attr:`t_rx` is when the last frame was received (perf counter, ns).
    """

    def __init__(
        self,
        bus: can.BusABC,
        log: Callable[[can.Message], None] | None = None,
        name: Callable[[int], str] = lambda arb: f"0x{arb:03X}",
    ) -> None:
        self.bus = bus
        self.log = log
        self.name = name
        self.t_rx = 0

    def send(self, arbitration_id: int, data: bytes) -> None:
        msg = can.Message(
            timestamp=time.time(), arbitration_id=arbitration_id, data=data, is_extended_id=False, is_rx=False
        )
        try:
            self.bus.send(msg)
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            raise BusFault(
                f"sending {self.name(arbitration_id)} failed: {type(exc).__name__}: {exc}"
            ) from exc
        if self.log is not None:
            self.log(msg)

    def recv(self, timeout: float) -> can.Message | None:
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            raise BusFault(f"receiving failed, the bus is gone: {type(exc).__name__}: {exc}") from exc
        if msg is not None:
            self.t_rx = time.perf_counter_ns()
            if self.log is not None:
                self.log(msg)
        return msg
