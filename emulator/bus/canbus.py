"""The emulated drive as a python-can interface: ``interface: emulator``.

:class:`EmulatorBus` embeds the drive node(s) of an emulator settings file (``channel``:
its path; none or ``default``: the defaults; keyword arguments override its keys) and
runs them in lockstep inside ``send``: each frame the controller sends is taken by every
node at once, and whatever the drives answer is waiting in ``recv`` when ``send``
returns.  No thread, no process, no socket: the whole protocol and loop path at the
speed of the code.

Its wire (:class:`LockstepWire`) still carries no more than the bitrate (``bitrate``,
else the settings' ``serve.bitrate``): frames go on it back to back, each for its bits'
time, on the drive's clock; a frame is taken at once, and what it would have waited is
accounted.  A sender whose frames would wait longer than its transmit queue holds is
refused (``CanOperationError``, as a kernel's ENOBUFS), so a loop the bus cannot carry
fails here as on a real bus, not only there.

python-can finds it through the ``can.interface`` entry point, so it works wherever a bus
is configured (``drive run -i emulator -c emulator.yaml``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import can

from drive.protocol.busload import fd_frame_bits, frame_bits
from drive.protocol.states import DriveState
from drive.settings.emulator import load_emulator_settings
from emulator.bus.hub import BITRATE, DRIVE_TX_QUEUE, TX_QUEUE
from emulator.drives.node import DriveNode

ENABLED = DriveState.ENABLED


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


class _Wire(can.BusABC):
    """What a node sends goes on the wire, then into the bus's receive queue; a node
    receives nothing by itself."""

    def __init__(self, out: deque[can.Message], wire: LockstepWire, clock: EmulatorBus) -> None:
        self._out = out
        self.arrived = threading.Event()  # wakes a reader waiting in another thread (a Notifier's)
        self._wire = wire
        self._clock = clock
        super().__init__(channel="emulator-wire")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._wire.carry(msg, self._clock.timed_sample(), DRIVE_TX_QUEUE):
            raise can.CanOperationError(refusal(self._wire, DRIVE_TX_QUEUE))
        self._out.append(msg)
        self.arrived.set()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


class EmulatorBus(can.BusABC):
    emulated = True  # only the emulator's drives are on it (drive.base.bus.is_emulated)
    lockstep = True  # they advance a sample per command (drive.base.bus.is_lockstep)

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        path = None if channel in (None, "", "default") else str(channel)
        overrides = {k: v for k, v in kwargs.items() if k not in ("can_filters", "receive_own_messages")}
        overrides["mode"] = "lockstep"
        if isinstance(overrides.get("firmware"), float):  # python-can casts "0.6" to a number
            overrides["firmware"] = f"{overrides['firmware']:g}"
        bitrate = overrides.pop("bitrate", None)
        # CAN FD as python-can's interfaces take it: fd=True, the data phase's data_bitrate
        fd, data_bitrate = bool(overrides.pop("fd", False)), overrides.pop("data_bitrate", None)
        settings = load_emulator_settings(path, overrides)
        codec = settings.codec
        serve = settings.serve
        nominal = bitrate or (serve.bitrate if serve else BITRATE)
        self.wire = LockstepWire(nominal, settings.dt, (data_bitrate or nominal) if fd else None)
        self.tx_queue = serve.tx_queue if serve else TX_QUEUE
        self._queue: deque[can.Message] = deque()
        self._port = _Wire(self._queue, self.wire, self)
        self.nodes = [DriveNode(s, self._port, codec) for s in settings.per_axis()]
        self.channel_info = f"emulator {path or 'defaults'}"
        super().__init__(channel=channel, can_filters=kwargs.get("can_filters"))
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20

    def timed_sample(self) -> int:
        """The drives' clock, the newest sample any has reached, where it runs (a drive is
        enabled); else -1."""
        nodes = self.nodes
        if len(nodes) == 1:  # every frame asks: the one drive's, without a generator
            node = nodes[0]
            return node.stats.steps if node.state is ENABLED else -1
        if not any(node.state is ENABLED for node in nodes):
            return -1
        return max(node.stats.steps for node in nodes)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd and self.wire.data_bitrate is None:  # as a classic controller refuses one
            raise can.CanOperationError(
                f"a CAN FD frame (0x{msg.arbitration_id:X}, {len(msg.data)} bytes) on the emulator's "
                "classic bus: open it with fd=True (and data_bitrate) to carry CAN FD"
            )
        if len(msg.data) > (64 if msg.is_fd else 8):
            raise can.CanOperationError(
                f"a frame of {len(msg.data)} bytes (0x{msg.arbitration_id:X}): a "
                + ("CAN FD frame carries at most 64" if msg.is_fd else "classic frame carries at most 8")
            )
        if not self.wire.carry(msg, self.timed_sample(), self.tx_queue):
            raise can.CanOperationError(refusal(self.wire, self.tx_queue))
        for node in self.nodes:
            node.take(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The drives' next answer; what is already queued is taken without python-can's
        generic wait loop (two clock reads and a log call a frame), filters still applied."""
        queue = self._queue
        while queue:
            msg = queue.popleft()
            msg.timestamp = time.time()
            if self._matches_filters(msg):
                return msg
        if timeout is not None and timeout <= 0.0:  # a poll (the loop's drain, every tick)
            return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._queue:
            msg = self._queue.popleft()
            msg.timestamp = time.time()
            return msg, False
        if timeout:  # nothing comes until something is sent, from another thread: wait for it
            arrived = self._port.arrived
            arrived.wait(timeout)
            arrived.clear()
            if self._queue:
                msg = self._queue.popleft()
                msg.timestamp = time.time()
                return msg, False
        return None, False

    def shutdown(self) -> None:
        self._port.shutdown()
        super().shutdown()
