"""The in-process bus's wire (``interface: emulator``): frames back to back at the bitrate,
on the drives' clock.  Apart from :mod:`emulator.bus.canbus` so that the compiled build
compiles it: it is asked twice a frame (the controller's command and the drive's reply),
and the clock it reads is the newest sample of the bus's drives."""

from __future__ import annotations

from typing import Any

import can

from drive.protocol.busload import fd_frame_bits, frame_bits
from drive.protocol.states import DriveState
from emulator.drives.node import DriveNode

ENABLED = DriveState.ENABLED


def newest_sample(nodes: list[DriveNode]) -> int:
    """The drives' clock: the newest sample any has reached, where it runs (a drive is
    enabled); else -1."""
    enabled, newest = False, 0
    for node in nodes:
        if node.state is ENABLED:
            enabled = True
        steps = node.stats.steps
        if steps > newest:
            newest = steps
    return newest if enabled else -1


class LockstepWire:
    """The in-process bus's wire: frames back to back at ``bitrate`` (a CAN FD frame's data
    phase at ``data_bitrate`` where its BRS is set), on the drive's clock (its sample count
    times ``dt``); :meth:`carry` says whether a frame fits its sender's queue, and the counts
    are the bus's report."""

    def __init__(self, bitrate: float, dt: float, data_bitrate: float | None = None) -> None:
        self.bitrate, self.dt = float(bitrate), dt
        self.data_bitrate = float(data_bitrate) if data_bitrate else None  # None: not a CAN FD bus
        # each classic frame's time on the wire, worst-case stuffing as the hub's, by DLC:
        # standard, extended
        self._time = tuple([frame_bits(n, ext)[1] / self.bitrate for n in range(9)] for ext in (False, True))
        self._fd_time: dict[tuple[bool, bool, int], float] = {}  # (extended, BRS, length): s
        self.busy_until = 0.0  # s of drive time: when the wire is free again
        self.now = 0.0  # s of drive time: the newest sample's start
        self.busy = 0.0  # s the wire carried frames
        self.frames = 0
        self.refused = 0
        self.max_wait = 0.0  # s: the longest a frame waited for the wire

    def frame_time(self, msg: can.Message) -> float:
        """How long ``msg`` holds the wire, s."""
        if not msg.is_fd:
            return self._time[msg.is_extended_id][len(msg.data)]
        key = (bool(msg.is_extended_id), bool(msg.bitrate_switch), len(msg.data))
        took = self._fd_time.get(key)
        if took is None:
            nominal, data = fd_frame_bits(key[2], key[0])
            fast = self.data_bitrate if key[1] and self.data_bitrate else self.bitrate
            took = self._fd_time[key] = nominal / self.bitrate + data / fast
        return took

    def carry(self, msg: can.Message, sample: int, queue: int) -> bool:
        """``msg``, sent at drive ``sample``, on the wire behind what is there; refused where
        more than ``queue`` frames like it would wait ahead of it.  A ``sample`` below 0: the
        drive's clock does not run (no drive enabled): in lockstep no time passes between
        frames then (the set-up's SDO, the handshake), so they are counted and never wait."""
        if sample < 0:
            self.frames += 1
            return True
        now = sample * self.dt
        if now > self.now:
            self.now = now
        took = self.frame_time(msg) if msg.is_fd else self._time[msg.is_extended_id][len(msg.data)]
        start = self.busy_until if self.busy_until > now else now
        if start - now > queue * took:
            self.refused += 1
            return False
        self.busy_until = start + took
        self.busy += took
        self.frames += 1
        if start - now > self.max_wait:
            self.max_wait = start - now
        return True

    def sent(self, msg: can.Message, nodes: list[DriveNode], queue: int) -> bool:
        """:meth:`carry` at the drives' clock (:func:`newest_sample`)."""
        return self.carry(msg, newest_sample(nodes), queue)

    def report(self) -> dict[str, Any]:
        elapsed = max(self.busy_until, self.now + self.dt)
        return {
            "bitrate": self.bitrate,
            "data_bitrate": self.data_bitrate,
            "load": self.busy / elapsed,
            "frames": self.frames,
            "refused": self.refused,
            "max_wait_us": 1e6 * self.max_wait,
        }


def refusal(wire: LockstepWire, queue: int) -> str:
    return (
        f"Transmit buffer full: {queue} frames wait for the emulator's {wire.bitrate / 1e3:g} kbit/s "
        "bus (ENOBUFS)"
    )
