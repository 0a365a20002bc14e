"""The buses of one loop: each a :class:`Lane`, and frames taken from all of them as they come.

A lane is one bus with what belongs to it alone: its port (and so its counts, its
foreign-sender and extended-frame checks, its log channel), the axes on it, the frames
its drives need every period (a SYNC, a heartbeat) and who else had it since the last
position.  The loop's supervisor judges every axis, whatever its bus; a lane's E2E
windows are its own (:attr:`Lane.key`), since two buses carry the same ids.

:class:`AnyLane` takes the next frame of any lane without a thread a frame and without
polling: what each bus already holds first, in turn, then one wait on them all.  The
wait is ``select`` on their sockets where every bus has one (SocketCAN, socketcand), a
queue fed by python-can's :class:`~can.Notifier` (a thread a bus) where one has none,
and, where every bus is a lockstep peer (the drives answer within the send, on this
thread), the first bus's own wait.
"""

from __future__ import annotations

import queue
import select
from collections.abc import Callable

import can

from drive.errors import BusFault
from drive.protocol.profile import Frame
from drive.runtime.axis import Axis
from drive.runtime.port import Port

LANE_SHIFT = 40  # a lane's index this far up in an E2E window's key: above every id and flag


class Lane:
    """One bus of the loop (see the module's text); ``index`` is its place in the loop's
    list, told to each of its axes (:attr:`Axis.lane`)."""

    def __init__(
        self,
        port: Port,
        axes: list[Axis],
        bitrate: float = 1e6,
        name: str = "",
        index: int = 0,
        data_ratio: float = 1.0,
    ) -> None:
        self.port = port
        self.axes = axes
        self.bitrate = bitrate  # of the bus, for what share of it a flood took
        self.data_ratio = data_ratio  # the nominal over the data bit rate (CAN FD), for the same
        self.name = name
        self.index = index
        self.key = index << LANE_SHIFT
        profiles = [axis.profile for axis in axes]
        self.profiles = profiles
        # the bus's periodic frames (a SYNC), once per tick whatever the number of axes
        self.cycle = list(dict.fromkeys(f for p in profiles for f in p.cycle_frames()))
        # and those every so many periods (a controller's heartbeat), with them
        self.periodic = list(dict.fromkeys(f for p in profiles for f in p.periodic()))
        self.cycles = 0
        self.extended = any(p.extended for p in profiles)  # 29-bit ids are ours too
        self.polled = [p for p in profiles if p.polls]
        self.feeding: list[Frame] = []  # sent once a period too while the start-up waits
        self.after_cycle: list[Frame] = []  # sent right after each period's cycle frames (the stop)
        self.others: dict[int, int] = {}  # bits of frames of no axis's, by id, since the last position
        self.others_since = 0  # when that position came (monotonic ns)
        self.out: list[Frame] = []  # this tick's frames (one list, reused)
        for axis in axes:
            axis.lane = index


def _fileno(bus: can.BusABC) -> int:
    try:
        return bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return -1


class _Queued(can.Listener):
    """A bus's frames, and its failure, into the queue the loop waits on, with its lane."""

    def __init__(self, into: queue.SimpleQueue[tuple[int, object]], index: int) -> None:
        self.into = into
        self.index = index

    def on_message_received(self, msg: can.Message) -> None:
        self.into.put((self.index, msg))

    def on_error(self, exc: Exception) -> None:
        self.into.put((self.index, exc))


class AnyLane:
    """The next frame of any of ``lanes`` (see the module's text); ``ns``: the loop's clock."""

    def __init__(self, lanes: list[Lane], ns: Callable[[], int], lockstep: bool) -> None:
        self.lanes = lanes
        self.ns = ns
        self.turn = 0  # the lane looked at first next time: each in turn, so none starves
        self.lockstep = lockstep
        fds = [_fileno(lane.port.bus) for lane in lanes]
        self.fds = fds if not lockstep and min(fds) >= 0 else []
        self.by_fd = dict(zip(fds, lanes, strict=True))
        self.queue: queue.SimpleQueue[tuple[int, object]] | None = None
        self.notifiers: list[can.Notifier] = []
        if not lockstep and not self.fds:
            self.queue = queue.SimpleQueue()
            self.notifiers = [
                can.Notifier(lane.port.bus, [_Queued(self.queue, lane.index)], timeout=0.1) for lane in lanes
            ]

    def next(self, timeout: float) -> tuple[Lane, can.Message] | None:
        """The next frame and its lane, waiting up to ``timeout`` s; None if none came."""
        if self.queue is not None:
            return self._queued(timeout)
        deadline = self.ns() + round(timeout * 1e9)
        lanes = self.lanes
        n = len(lanes)
        while True:
            for j in range(n):  # what a bus holds already (a backend's buffer, a lockstep answer)
                lane = lanes[(self.turn + j) % n]
                msg = lane.port.recv(0.0)
                if msg is not None:
                    self.turn = lane.index + 1 if lane.index + 1 < n else 0
                    return lane, msg
            left = (deadline - self.ns()) * 1e-9
            if left <= 0:
                return None
            if self.fds:
                try:
                    ready, _, _ = select.select(self.fds, [], [], left)
                except OSError as exc:
                    raise BusFault(f"receiving failed, a bus is gone: {exc}") from exc
                if ready:  # its frame is read by the round above, with the others' in turn
                    self.turn = self.by_fd[ready[0]].index
            else:  # lockstep: nothing comes but in answer to a send; the first bus waits as one bus does
                lane = lanes[0]
                msg = lane.port.recv(left)
                if msg is not None:
                    return lane, msg
                return None

    def _queued(self, timeout: float) -> tuple[Lane, can.Message] | None:
        assert self.queue is not None
        try:
            index, item = self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait()
        except queue.Empty:
            return None
        lane = self.lanes[index]
        if isinstance(item, BaseException):
            raise BusFault(f"receiving failed, the bus is gone: {type(item).__name__}: {item}")
        assert isinstance(item, can.Message)
        return lane, lane.port.take(item)

    def close(self) -> None:
        for notifier in self.notifiers:
            notifier.stop()
        self.notifiers = []
