"""The emulated drive as a python-can interface: ``interface: emulator``.

:class:`EmulatorBus` embeds the drive node(s) of an emulator settings file (``channel``:
its path; none or ``default``: the defaults; keyword arguments override its keys) and
runs them in lockstep inside ``send``: each frame the controller sends is taken by every
node at once, and whatever the drives answer is waiting in ``recv`` when ``send``
returns.  No thread, no process, no socket: the whole protocol and loop path at the
speed of the code.

Its wire (:class:`~emulator.bus.wire.LockstepWire`) still carries no more than the bitrate (``bitrate``,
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

from drive.settings.emulator import load_emulator_settings
from emulator.bus.hub import BITRATE, DRIVE_TX_QUEUE, TX_QUEUE
from emulator.bus.wire import LockstepWire, refusal
from emulator.drives.node import DriveNode


class _Wire(can.BusABC):
    """What a node sends goes on the wire, then into the bus's receive queue; a node
    receives nothing by itself."""

    def __init__(self, out: deque[can.Message], wire: LockstepWire, nodes: list[DriveNode]) -> None:
        self._out = out
        self.arrived = threading.Event()  # wakes a reader waiting in another thread (a Notifier's)
        self._wire = wire
        self._nodes = nodes
        super().__init__(channel="emulator-wire")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._wire.sent(msg, self._nodes, DRIVE_TX_QUEUE):
            raise can.CanOperationError(refusal(self._wire, DRIVE_TX_QUEUE))
        self._out.append(msg)
        arrived = self.arrived
        if not arrived.is_set():  # set takes a lock and notifies: only where a reader may wait
            arrived.set()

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
        self.nodes: list[DriveNode] = []
        self._port = _Wire(self._queue, self.wire, self.nodes)
        self.nodes.extend(DriveNode(s, self._port, codec) for s in settings.per_axis())
        self.channel_info = f"emulator {path or 'defaults'}"
        super().__init__(channel=channel, can_filters=kwargs.get("can_filters"))
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20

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
        if not self.wire.sent(msg, self.nodes, self.tx_queue):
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
