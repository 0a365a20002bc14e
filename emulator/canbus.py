"""The emulated drive as a python-can interface: ``interface: emulator``.

:class:`EmulatorBus` embeds the drive node(s) of an emulator settings file (``channel``:
its path; none or ``default``: the defaults; keyword arguments override its keys) and
runs them in lockstep inside ``send``: each frame the controller sends is taken by every
node at once, and whatever the drives answer is waiting in ``recv`` when ``send``
returns.  No thread, no process, no socket: the whole protocol and loop path at the
speed of the code.  python-can finds it through the ``can.interface`` entry point, so it
works wherever a bus is configured (``drive run -i emulator -c emulator.yaml``).
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import can

from drive.settings.emulator import load_emulator_settings
from emulator.node import DriveNode


class _Wire(can.BusABC):
    """What a node sends lands in the bus's receive queue; a node receives nothing by itself."""

    def __init__(self, out: deque[can.Message]) -> None:
        self._out = out
        super().__init__(channel="emulator-wire")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._out.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


class EmulatorBus(can.BusABC):
    emulated = True  # only the emulator's drives are on it (drive.base.bus.is_emulated)

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        path = None if channel in (None, "", "default") else str(channel)
        overrides = {k: v for k, v in kwargs.items() if k not in ("can_filters", "receive_own_messages")}
        overrides["mode"] = "lockstep"
        if isinstance(overrides.get("firmware"), float):  # python-can casts "0.6" to a number
            overrides["firmware"] = f"{overrides['firmware']:g}"
        overrides.pop("bitrate", None)
        settings = load_emulator_settings(path, overrides)
        codec = settings.codec
        self._queue: deque[can.Message] = deque()
        self._wire = _Wire(self._queue)
        self.nodes = [DriveNode(s, self._wire, codec) for s in settings.per_axis()]
        self.channel_info = f"emulator {path or 'defaults'}"
        super().__init__(channel=channel, can_filters=kwargs.get("can_filters"))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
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
        if timeout:  # nothing will come until something is sent: as a quiet bus would, wait
            time.sleep(timeout)
        return None, False

    def shutdown(self) -> None:
        self._wire.shutdown()
        super().shutdown()
