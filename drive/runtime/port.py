"""Frames to and from the bus, each logged; any backend failure becomes one :class:`BusFault`.

What the port does not trust about the bus it judges here, since every frame of every
phase (set-up, start, run, stop) passes through it:

- a frame received on an id the controller sends is someone else's (:class:`ForeignSender`):
  with the echo off, no transport hands a sender its own frames back;
- a 29-bit (extended) frame is someone else's whatever its low bits (J1939, a BMS, a
  gateway on a shared bus): counted, logged, never read as one of ours;
- an error frame is counted by what it reports, and bus-off or error-passive ends the run;
- a send the backend refuses (a full transmit queue: ENOBUFS, "Transmit buffer full") is
  retried within the tick; the frame is given up after ``send_tries`` and counted, and
  ``max_send_failures`` frames given up in a row end the run naming the error;
- a frame's arrival is the backend's receive timestamp (the kernel's on SocketCAN), not the
  moment the process read it; a timestamp that is not this host's recent past is counted
  and replaced by the read time;
- received frames' timestamps are made non-decreasing in the order they pass here (a
  frame older than the last one received is given its time), as the placing of the
  drive's time by them needs (:mod:`drive.protocol.drivetime`).  A traffic log keeps
  them as they are, so its replay places every frame as the loop did; except python-can's
  ASC and candump writers, which write a frame older than the frame before it (one sent
  meanwhile) at that frame's time.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import can

from drive.base.timesource import SYSTEM, TimeSource
from drive.errors import BusFault as BusFault  # raised here (and named from here too)
from drive.errors import ForeignSender as ForeignSender
from drive.protocol import buserrors
from drive.protocol.profile import frame_key, message

TIMESTAMP_WINDOW_S = 1.0  # a receive timestamp older than this, or in the future, is not trusted


@dataclass
class PortCounts:
    error_frames: int = 0
    bus_errors: Counter[str] = field(default_factory=Counter)  # by what the error frames report
    send_retries: int = 0  # sends the backend refused and that were tried again
    send_failures: int = 0  # frames given up after every try
    untrusted_timestamps: int = 0  # receive timestamps replaced by the read time
    extended_frames: int = 0  # 29-bit frames: someone else's (every protocol here speaks 11-bit ids)


class Port:
    """The loop's only door to the bus.

    ``log`` gets every frame sent and received, in that order; ``name`` names an id in
    error messages; ``own_ids``: the ids this controller sends, which nobody else may.
    :attr:`t_rx` is when the last frame arrived (its receive timestamp, on ``clock``'s
    monotonic time, ns), :attr:`t_read` when the process read it.
    """

    def __init__(
        self,
        bus: can.BusABC,
        log: Callable[[can.Message], None] | None = None,
        name: Callable[[int], str] = lambda arb: f"0x{arb:03X}",
        own_ids: Iterable[int] = (),
        send_tries: int = 3,
        max_send_failures: int = 10,
        retry_wait_s: float = 100e-6,
        clock: TimeSource = SYSTEM,
        channel: int | None = None,
    ) -> None:
        self.bus = bus
        self.channel = channel  # each frame's, as the log keeps it, where the loop has several buses
        self.clock = clock
        self._ns, self._wall = clock.ns, clock.wall  # read on every frame: looked up once
        self.log = log
        self.name = name
        self.own_ids = frozenset(own_ids)
        self.send_tries = send_tries
        self.max_send_failures = max_send_failures
        self.retry_wait_s = retry_wait_s
        self.counts = PortCounts()
        self.t_rx = self.t_read = 0
        self.stamp = 0.0  # the last received frame's timestamp (time.time() s): none goes below it
        self._failed_in_a_row = 0
        self.send_error = ""  # why the last frame given up was

    def send(self, arbitration_id: int, data: bytes) -> float:
        """Send a frame; its timestamp (as logged), also where it was given up."""
        msg = message(arbitration_id, data, self._wall(), is_rx=False)
        if self.channel is not None:
            msg.channel = self.channel
        try:
            self.bus.send(msg)
        except can.CanOperationError as exc:  # a full transmit queue, say: worth another try
            if not self._retry(msg, exc):
                return msg.timestamp
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            self.counts.send_failures += 1
            self.send_error = f"sending {self.name(arbitration_id)} failed: {type(exc).__name__}: {exc}"
            raise BusFault(self.send_error) from exc
        self._failed_in_a_row = 0
        if self.log is not None:
            self.log(msg)
        return msg.timestamp

    def _retry(self, msg: can.Message, exc: Exception) -> bool:
        """Whether ``msg`` went out on another try; raises after too many frames given up."""
        c = self.counts
        for _ in range(self.send_tries - 1):
            c.send_retries += 1
            self.clock.sleep(self.retry_wait_s)  # a transmit queue drains at the bus's pace
            try:
                self.bus.send(msg)
                return True
            except can.CanOperationError as again:
                exc = again
            except Exception as other:
                c.send_failures += 1
                self.send_error = (
                    f"sending {self.name(msg.arbitration_id)} failed: {type(other).__name__}: {other}"
                )
                raise BusFault(self.send_error) from other
        c.send_failures += 1
        self.send_error = f"{self.name(msg.arbitration_id)} given up after {self.send_tries} tries: {exc}"
        self._failed_in_a_row += 1
        if self._failed_in_a_row >= self.max_send_failures:
            raise BusFault(
                f"sending failed for {self._failed_in_a_row} frames in a row, {self.send_tries} tries "
                f"each (last {self.name(msg.arbitration_id)}): {exc}"
            ) from exc
        return False

    def recv(self, timeout: float) -> can.Message | None:
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            raise BusFault(f"receiving failed, the bus is gone: {type(exc).__name__}: {exc}") from exc
        if msg is None:
            return None
        return self.take(msg)

    def take(self, msg: can.Message) -> can.Message:
        """A frame read from the bus, here or by a thread that reads it for the loop
        (:class:`~drive.runtime.lanes.AnyLane`): stamped, logged and judged."""
        if self.channel is not None:
            msg.channel = self.channel
        self.t_read = now = self._ns()
        wall = self._wall()
        age = wall - msg.timestamp
        stamp = msg.timestamp
        if not -0.001 < age < TIMESTAMP_WINDOW_S:
            stamp = wall
            self.counts.untrusted_timestamps += 1
        if stamp < self.stamp:
            stamp = self.stamp
        msg.timestamp = self.stamp = stamp
        behind = int((wall - stamp) * 1e9 + 0.5)  # the window lets a stamp be 1 ms ahead: then 0
        self.t_rx = now - behind if behind > 0 else now
        if self.log is not None:
            self.log(msg)
        if msg.is_error_frame:
            self._error_frame(msg)
        elif (key := frame_key(msg)) in self.own_ids:  # 0x00000101 is not 0x101
            arb = msg.arbitration_id
            said = f"0x{arb:08X}" if msg.is_extended_id else f"0x{arb:03X}"
            raise ForeignSender(
                f"{self.name(key)} ({said}) came from the bus, and this controller sends that id: "
                "another sender is on the bus (a second controller or master, or a misconfigured node)"
            )
        elif msg.is_extended_id:
            self.counts.extended_frames += 1
        return msg

    def _error_frame(self, msg: can.Message) -> None:
        c = self.counts
        c.error_frames += 1
        found = buserrors.kinds(msg)
        c.bus_errors.update(found)
        fatal = [k for k in found if k in buserrors.FATAL]
        if fatal:
            detail = bytes(msg.data[1:2]).hex() or "none"
            raise BusFault(
                f"the CAN controller reports {' and '.join(fatal)} (error frame class "
                f"0x{msg.arbitration_id:03X}, controller status {detail}): this node is off the bus"
            )
