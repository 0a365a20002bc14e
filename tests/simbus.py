"""A CAN bus on simulated time, and an ODrive on it, for tests of the loop without threads.

:class:`SimulatedBus` delivers frames at their scheduled times: ``recv(timeout)`` moves the
:class:`~drive.base.timesource.SimulatedTime` to the next frame due within the timeout,
or by the whole timeout when none is.  :class:`ODriveOnTime` is a drive on that time: its
Get_Encoder_Estimates every period from its start, a Heartbeat every 100 ms, closed-loop
control when asked; it can fall silent or slow down when a test says so.
"""

from __future__ import annotations

import functools
import heapq
import itertools
from collections.abc import Callable

import can

from drive.base.timesource import SimulatedTime
from drive.protocol.profiles.odrive import ODriveDatabase


class SimulatedBus(can.BusABC):
    def __init__(self, clock: SimulatedTime) -> None:
        self.clock = clock
        self._due: list[tuple[int, int, Frame]] = []  # (time ns, order, frame or its maker)
        self._order = itertools.count()
        self.sent: list[can.Message] = []
        self.sources: list[Callable[[int], None]] = []  # called with a time: schedule up to it
        self.refuse_sends = 0  # the next sends the transmit queue refuses
        self.broken: Exception | None = None  # raised by every send from now on (a closed socket)
        super().__init__(channel="simulated")

    def at(self, t_ns: int, arbitration_id: int, data: bytes, stamp: float | None = None) -> None:
        """Schedule a frame at ``t_ns``, its receive timestamp that instant (or ``stamp``)."""
        heapq.heappush(self._due, (t_ns, next(self._order), (arbitration_id, data, stamp)))

    def later(self, t_ns: int, make: Callable[[], tuple[int, bytes] | None]) -> None:
        """A frame at ``t_ns`` made then (a drive's state as it is at that instant), if any."""
        heapq.heappush(self._due, (t_ns, next(self._order), make))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.broken is not None:
            raise self.broken
        if self.refuse_sends:
            self.refuse_sends -= 1
            raise can.CanOperationError("Transmit buffer full")
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame due within ``timeout`` (simulated seconds), the clock moved to it;
        else ``None``, the clock moved by the whole timeout.  (python-can's own ``recv``
        would time its loop on the host's clock.)"""
        now = self.clock.now_ns
        deadline = now + (10**12 if timeout is None else round(timeout * 1e9))
        for source in self.sources:
            source(deadline)
        while self._due and self._due[0][0] <= deadline:
            t, _, frame = heapq.heappop(self._due)
            self.clock.now_ns = max(now, t)
            made = frame() if callable(frame) else frame
            if made is None:
                continue
            arb, data, stamp = made if len(made) == 3 else (*made, None)
            return can.Message(
                timestamp=self.clock.epoch + t * 1e-9 if stamp is None else stamp,
                arbitration_id=arb,
                data=data,
                is_extended_id=False,
            )
        self.clock.now_ns = deadline
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True


Frame = tuple[int, bytes, float | None] | Callable[[], tuple[int, bytes] | None]


class ODriveOnTime:
    """An ODrive 0.6 axis on a :class:`SimulatedBus`: positions every ``period_ns``, a
    heartbeat every 100 ms (half a period after its positions), each made when due."""

    def __init__(self, bus: SimulatedBus, node_id: int = 0, period_ns: int = 1_000_000) -> None:
        self.bus = bus
        self.db = ODriveDatabase(node_id)
        self.period_ns = period_ns
        self.next_ns = period_ns
        self.next_heartbeat_ns = 50_000_000
        self.state = self.db.idle
        self.obeys = True  # takes Set_Axis_State
        self.silent_from: int | None = None  # no frame from then on
        self.lose: set[int] = set()  # positions of these times are lost
        self.position = 0.0
        self._seen = 0
        bus.sources.append(self.schedule)

    def _take_requests(self) -> None:
        for msg in self.bus.sent[self._seen :]:
            if self.obeys and self.db.names.get(msg.arbitration_id) == "Set_Axis_State":
                self.state = int(self.db.decode("Set_Axis_State", msg.data)["Axis_Requested_State"])
        self._seen = len(self.bus.sent)

    def _live(self, t: int) -> bool:
        return self.silent_from is None or t < self.silent_from

    def _heartbeat(self, t: int) -> tuple[int, bytes] | None:
        if not self._live(t):
            return None
        self._take_requests()
        beat = {s.name: 0 for s in self.db.messages["Heartbeat"].signals}
        return self.db.encode("Heartbeat", {**beat, "Axis_State": self.state})

    def _estimate(self, t: int) -> tuple[int, bytes] | None:
        if not self._live(t) or t in self.lose:
            return None
        return self.db.encode("Get_Encoder_Estimates", {"Pos_Estimate": self.position, "Vel_Estimate": 0.0})

    def schedule(self, until_ns: int) -> None:
        """Each frame is made when due (its state, silence or loss as they are then)."""
        while self.next_heartbeat_ns <= until_ns:
            self.bus.later(self.next_heartbeat_ns, functools.partial(self._heartbeat, self.next_heartbeat_ns))
            self.next_heartbeat_ns += 100_000_000
        while self.next_ns <= until_ns:
            self.bus.later(self.next_ns, functools.partial(self._estimate, self.next_ns))
            self.next_ns += self.period_ns
