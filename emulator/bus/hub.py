"""The emulator's own bus when it serves other processes, as a CAN bus carries frames: one
at a time, at its bitrate, the lowest id first.

Members are the emulated drives and the server's clients.  Each member's frames wait in its
own transmit queue, in order, bounded as a CAN controller's is (``tx_queue`` frames): one
more is refused to that member alone (ENOBUFS, as SocketCAN says it), never to another.
Whenever the wire is free, the frames at the heads of the queues that were waiting by then
arbitrate and the lowest id wins (an 11-bit id before a 29-bit one of the same base id); it
holds the wire for its bits at the bitrate (:func:`drive.protocol.busload.frame_bits`, worst
case stuffing) and reaches every other member, never its sender.  So a flood on 0x7FF
delays a frame of a lower id by one frame at most, and takes no more than the wire leaves
it; a flood on 0x000 starves everyone else, as on a real bus.  Bus time is the host's
monotonic clock; one thread runs the bus (:class:`Hub`).

A drive that runs on its own thread (real time) reads a queue through :class:`NodePort`, a
python-can bus; a drive in lockstep is called inside delivery (:class:`LockstepMember`), so
a command from a client is answered on the server's thread with no hand-off.  A frame sent
while frames are being delivered (a lockstep drive's answer) queues behind them.
"""

from __future__ import annotations

import heapq
import itertools
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import can

from drive.protocol.busload import fd_frame_bits, frame_bits

BITRATE = 1_000_000  # bit/s: CAN's classic top rate, the emulator's default
TX_QUEUE = 64  # frames a member may have waiting for the wire
# an emulated drive's: it catches up at once on samples it missed while its process was
# stopped (a real drive has no such stall), and its queue holds that burst for the wire
DRIVE_TX_QUEUE = 2048


class Member(Protocol):
    def deliver(self, msg: can.Message) -> None:
        """Take a frame another member sent; must not block."""


def arbitration_key(msg: can.Message) -> int:
    """Lower wins: the 11-bit base id, then an 11-bit frame before a 29-bit one (its
    recessive SRR and IDE bits), then the 18 bits more."""
    arb = msg.arbitration_id
    if msg.is_extended_id:
        return ((arb >> 18) << 19) | (1 << 18) | (arb & 0x3FFFF)
    return arb << 19


def member_name(member: object) -> str:
    return str(getattr(member, "name", None) or type(member).__name__)


class _Sender:
    """One member's transmit queue, and what the report says of it."""

    __slots__ = (
        "bits",
        "capacity",
        "frames",
        "gone",
        "leaving",
        "max_wait_ns",
        "name",
        "origin",
        "queue",
        "refused",
    )

    def __init__(self, origin: object, capacity: int) -> None:
        self.origin = origin
        self.name = member_name(origin)
        self.capacity = int(getattr(origin, "tx_queue", None) or capacity)
        self.queue: deque[tuple[int, can.Message]] = deque()  # (queued, bus time ns; frame)
        self.bits = self.frames = self.refused = self.max_wait_ns = 0
        self.gone = False  # it left the bus: its head, still in the hub's heaps, is passed over
        self.leaving = False  # it left with frames queued: they go out first, as a controller's do


# a sender's head frame in one of the hub's heaps: (when it was queued or its id's key, a
# tie-break, the sender)
Head = tuple[int, int, _Sender]


class Hub:
    """The bus, run by one thread, its runner (the server's; in a test, the test's own):
    only the runner puts frames on the wire and delivers them, so the wire needs no lock
    and a drive's thread never waits on another's deliveries.  A frame sent on another
    thread is queued and the runner told (:attr:`on_wait`); the runner calls
    :meth:`advance` when :meth:`due_in` says the wire frees.  ``clock``: bus time, ns."""

    def __init__(
        self,
        bitrate: int = BITRATE,
        tx_queue: int = TX_QUEUE,
        clock: Callable[[], int] = time.monotonic_ns,
        data_bitrate: int | None = None,
    ) -> None:
        """``data_bitrate``: a CAN FD bus, its data phase at that rate; None: classic."""
        self.bitrate = bitrate
        self.fd = data_bitrate is not None
        self._data_ratio = bitrate / data_bitrate if data_bitrate else 1.0
        self.tx_queue = tx_queue
        self.clock = clock
        self.runner = threading.get_ident()  # until a server takes the bus over
        self.on_wait: Callable[[], None] | None = None  # tells the runner a frame waits
        self._members: tuple[Member, ...] = ()
        self._senders: dict[object, _Sender] = {}
        self._lock = threading.Lock()  # joining, leaving and the heads of the queues; never held to deliver
        # each sender with frames has its head frame in one of two heaps: queued later than
        # the wire last freed (by the time it was queued), or waiting for it (by its id's
        # arbitration key), so that a frame on the wire costs O(log n) senders, not O(n)
        self._later: list[Head] = []
        self._contending: list[Head] = []
        self._order = itertools.count()
        self.free_at = 0  # bus time the wire is free from
        self._delivering = False  # the runner is delivering: a frame it sends meanwhile queues
        self._ns_per_bit = 1e9 / bitrate
        self.started_ns = clock()
        self._gone: dict[str, list[int]] = {}  # the report's figures of senders that left

    def join(self, member: Member) -> None:
        with self._lock:
            self._members = (*self._members, member)

    def leave(self, member: Member) -> None:
        """``member`` hears no more frames; the frames it queued still go out, in their
        turn, as a CAN controller sends what was written to it (a client that sends and
        closes at once: its frame reaches the bus)."""
        with self._lock:
            self._members = tuple(m for m in self._members if m is not member)
            sender = self._senders.get(member)
            if sender is None:
                return
            if sender.queue:
                sender.leaving = True
            else:
                self._retire(sender)

    def _retire(self, sender: _Sender) -> None:
        """Under the lock: ``sender`` is off the bus; the report keeps its figures."""
        sender.gone = True
        self._senders.pop(sender.origin, None)
        if sender.frames + sender.refused:
            self._gone[sender.name] = [sender.bits, sender.frames, sender.refused, sender.max_wait_ns]

    def _sender(self, origin: object) -> _Sender:
        sender = self._senders.get(origin)
        if sender is None:
            with self._lock:
                sender = self._senders.setdefault(origin, _Sender(origin, self.tx_queue))
        return sender

    def room(self, origin: object) -> bool:
        """Whether ``origin``'s transmit queue takes another frame."""
        sender = self._senders.get(origin)
        return sender is None or len(sender.queue) < sender.capacity

    def backlog(self, origin: object) -> int:
        """Frames of ``origin``'s waiting for the wire."""
        sender = self._senders.get(origin)
        return 0 if sender is None else len(sender.queue)

    def send(self, msg: can.Message, origin: object) -> bool:
        """Queue ``msg`` for the wire (on the runner, send it if the wire is free); False
        if ``origin``'s transmit queue is full: the frame is refused and counted, and
        nothing else changes."""
        sender = self._sender(origin)
        if len(sender.queue) >= sender.capacity:
            sender.refused += 1
            return False
        now = self.clock()
        with self._lock:
            if not sender.queue:  # its first frame waiting: it heads its queue
                heapq.heappush(self._later, (now, next(self._order), sender))
            sender.queue.append((now, msg))
        if threading.get_ident() != self.runner:
            if self.on_wait is not None:
                self.on_wait()
        elif not self._delivering and self.free_at <= now:  # busy: the runner sends it when due
            self._pump(now)
        return True

    def advance(self) -> None:
        """On the runner: send what waits, as far as the wire is free by now."""
        if not self._delivering:
            self._pump(self.clock())

    def due_in(self) -> float | None:
        """Seconds until the wire frees for a frame that waits; None if none waits."""
        if not (self._later or self._contending):
            return None
        return max(0.0, (self.free_at - self.clock()) * 1e-9)

    def _pump(self, now: int) -> None:
        """Put frames on the wire while it is free by ``now``, each to every member but
        its sender."""
        self._delivering = True
        try:
            while True:
                taken = self._next(now)
                if taken is None:
                    return
                sender, start, queued, msg = taken
                if msg.is_fd:  # its data phase at the data rate where BRS is set, in nominal bits
                    nominal, data = fd_frame_bits(len(msg.data), msg.is_extended_id)
                    bits = nominal + round(data * (self._data_ratio if msg.bitrate_switch else 1.0))
                else:
                    bits = frame_bits(len(msg.data), msg.is_extended_id)[1]
                self.free_at = start + round(bits * self._ns_per_bit)
                sender.bits += bits
                sender.frames += 1
                sender.max_wait_ns = max(sender.max_wait_ns, start - queued)
                if sender.leaving and not sender.queue:  # its last frame: now it is gone
                    with self._lock:
                        self._retire(sender)
                origin = sender.origin
                for member in self._members:
                    if member is not origin:
                        member.deliver(msg)
                now = self.clock()
        finally:
            self._delivering = False

    def _next(self, now: int) -> tuple[_Sender, int, int, can.Message] | None:
        """The frame that wins the wire when it frees, if that is by ``now``: every head
        queued by then arbitrates and the lowest id wins; with its sender, the time it
        starts on the wire and the time it was queued.  The winner's next frame heads its
        queue."""
        later, contending = self._later, self._contending
        with self._lock:
            while later and later[0][2].gone:
                heapq.heappop(later)
            while contending and contending[0][2].gone:
                heapq.heappop(contending)
            if contending:  # they were queued before the wire last freed: it starts at once
                start = self.free_at
            elif later:
                start = max(self.free_at, later[0][0])
            else:
                return None
            if start > now:  # the wire is busy with an earlier frame
                return None
            while later and later[0][0] <= start:
                sender = heapq.heappop(later)[2]
                if not sender.gone:
                    heapq.heappush(
                        contending, (arbitration_key(sender.queue[0][1]), next(self._order), sender)
                    )
            sender = heapq.heappop(contending)[2]
            queued, msg = sender.queue.popleft()
            if sender.queue:
                heapq.heappush(later, (sender.queue[0][0], next(self._order), sender))
        return sender, start, queued, msg

    def report(self) -> dict[str, Any]:
        """Bus load and each sender's share of the wire, frames refused for a full
        transmit queue, the longest wait for the wire, over the bus's life so far (the
        busiest 16 senders)."""
        span_bits = max(1.0, (self.clock() - self.started_ns) / self._ns_per_bit)
        figures = dict(self._gone)
        for s in list(self._senders.values()):
            figures[s.name] = [s.bits, s.frames, s.refused, s.max_wait_ns]
        busiest = sorted(figures.items(), key=lambda kv: -(kv[1][0] + kv[1][2]))[:16]
        return {
            "bitrate": self.bitrate,
            "load": round(sum(f[0] for f in figures.values()) / span_bits, 4),
            "senders": {
                name: {
                    "frames": frames,
                    "share": round(bits / span_bits, 4),
                    "max_wait_us": round(wait * 1e-3, 1),
                    "refused": refused,
                }
                for name, (bits, frames, refused, wait) in busiest
            },
        }


def full(hub: Hub) -> str:
    return f"Transmit buffer full: {DRIVE_TX_QUEUE} frames wait for the emulator's bus (ENOBUFS)"


class NodePort(can.BusABC):
    """A drive's handle on the hub, read from its own thread."""

    tx_queue = DRIVE_TX_QUEUE

    def __init__(self, hub: Hub, name: str = "hub") -> None:
        self._hub = hub
        self.name = name
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.channel_info = f"emulator hub ({name})"
        super().__init__(channel=name)
        hub.join(self)

    def deliver(self, msg: can.Message) -> None:
        self._queue.put(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._hub.send(msg, self):
            raise can.CanOperationError(full(self._hub))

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

    tx_queue = DRIVE_TX_QUEUE

    def __init__(self, hub: Hub, done: threading.Event, name: str = "drive") -> None:
        self.hub = hub
        self.name = name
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
        if not self._hub.send(msg, self._member):
            raise can.CanOperationError(full(self._hub))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False
