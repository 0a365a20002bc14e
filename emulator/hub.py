"""The emulator's own bus when it serves other processes: every frame one member sends
reaches every other member, as on a CAN bus, and never comes back to its sender.

Members are the emulated drives and the server's clients.  A drive that runs on its own
thread (real time) reads a queue through :class:`NodePort`, a python-can bus; a drive in
lockstep is called inside the sender's ``send`` (:class:`LockstepMember`), as the
in-process emulator bus does, so a command from a client is answered on the server's own
thread with no hand-off between threads.  The member list is copied on write, so a member
may send while it is being delivered to (a drive answering a frame) without a lock held.
"""

from __future__ import annotations

import queue
import threading
from typing import Any, Protocol

import can


class Member(Protocol):
    def deliver(self, msg: can.Message) -> None:
        """Take a frame another member sent; must not block."""


class Hub:
    def __init__(self) -> None:
        self._members: tuple[Member, ...] = ()
        self._lock = threading.Lock()

    def join(self, member: Member) -> None:
        with self._lock:
            self._members = (*self._members, member)

    def leave(self, member: Member) -> None:
        with self._lock:
            self._members = tuple(m for m in self._members if m is not member)

    def send(self, msg: can.Message, origin: object) -> None:
        for member in self._members:
            if member is not origin:
                member.deliver(msg)


class NodePort(can.BusABC):
    """A drive's handle on the hub, read from its own thread."""

    def __init__(self, hub: Hub, name: str = "hub") -> None:
        self._hub = hub
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.channel_info = f"emulator hub ({name})"
        super().__init__(channel=name)
        hub.join(self)

    def deliver(self, msg: can.Message) -> None:
        self._queue.put(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._hub.send(msg, self)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout == 0:
                return self._queue.get_nowait(), False
            return self._queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False

    def shutdown(self) -> None:
        self._hub.leave(self)
        super().shutdown()


class LockstepMember:
    """A drive in lockstep on the hub: each frame delivered is taken at once, on the
    sender's thread.  Make the drive with :attr:`port` as its bus, then :meth:`attach` it;
    when it has run the samples its settings allow, ``done`` is set."""

    def __init__(self, hub: Hub, done: threading.Event) -> None:
        self.hub = hub
        self.done = done
        self.node: Any = None
        self._lock = threading.RLock()  # one thread serves every client; this keeps it so
        self.port: can.BusABC = _SendOnly(hub, self)

    def attach(self, node: Any) -> None:
        self.node = node
        self.hub.join(self)

    def deliver(self, msg: can.Message) -> None:
        with self._lock:
            node = self.node
            if self.done.is_set():
                return
            limit = node.limit
            node.take(msg, limit)
            if limit is not None and node.stats.steps >= limit:
                self.done.set()


class _SendOnly(can.BusABC):
    """What a lockstep drive sends goes on the hub; it receives by :meth:`LockstepMember.deliver`."""

    def __init__(self, hub: Hub, member: LockstepMember) -> None:
        self._hub = hub
        self._member = member
        self.channel_info = "emulator hub (lockstep drive)"
        super().__init__(channel="hub")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._hub.send(msg, self._member)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False
