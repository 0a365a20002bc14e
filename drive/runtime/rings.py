"""What the tick leaves for the decoded channels, in fixed memory: rows, frames, faults.

The tick copies its numbers into a :class:`TickRing` row of C doubles, and the port copies
each frame into a :class:`FrameRing` slot (one ``struct.pack_into``); neither allocates
nor waits.  A reader takes what was written since it last looked (``since``), on another
thread or, through a shared mapping (:class:`Block`), in another process: the live view's
(:mod:`drive.runtime.live`), which then never holds this interpreter's lock.  A reader
that falls a whole ring behind loses the oldest entries, and counts them.

Each ring's first 8 bytes hold the count written (int64), updated after the entry, so a
reader never takes an entry being written; entries the writer reached again while they
were copied are dropped.
"""

from __future__ import annotations

import mmap
import os
import struct
import tempfile
from typing import TYPE_CHECKING, Any

import can

from drive.protocol.states import DriveState

if TYPE_CHECKING:
    from drive.runtime.axis import Axis
    from drive.runtime.loop import ControlLoop

ROWS = 4096  # ticks a ring holds: 4 s at 1 kHz, far more than a reader's pause
FRAMES = 16384  # frames a ring holds
STATES = list(DriveState)
LOOP_COLUMNS = ("t_in", "tick", "compute", "latency", "late", "overruns", "stalls")
AXIS_COLUMNS = (
    "sample", "position", "reference", "error", "command", "applied",
    "speed", "theta1", "theta2", "excitation", "state",
)  # fmt: skip
FINAL = -1.0  # a row's tick: no tick, the states as the run stopped
FAULT_BYTES = 120  # of a fault's text, kept (UTF-8)


def terms_of(axes: list[Axis]) -> list[int]:
    """How many position terms each axis's controller estimates."""
    return [len(a.ctrl.terms.estimates) if a.ctrl.terms is not None else 0 for a in axes]


def row_width(terms: list[int]) -> int:
    return len(LOOP_COLUMNS) + sum(len(AXIS_COLUMNS) + n for n in terms)


class Block:
    """Memory for rings, ``size`` bytes: private, or a mapping another process can open
    (``shared``: a memfd on Linux, else a deleted temporary file; its descriptor
    :attr:`fd` is passed to the child)."""

    def __init__(self, size: int, shared: bool = False, fd: int | None = None) -> None:
        self.size = size
        self.fd = fd
        if fd is None and shared:
            memfd = getattr(os, "memfd_create", None)
            if memfd is not None:
                self.fd = memfd("friction-drive-channels")
            else:
                handle, path = tempfile.mkstemp()
                os.unlink(path)
                self.fd = handle
            os.ftruncate(self.fd, size)
        self.map: mmap.mmap | bytearray = mmap.mmap(self.fd, size) if self.fd is not None else bytearray(size)
        self.view = memoryview(self.map)
        self._used = 0

    def take(self, size: int) -> memoryview:
        """The next ``size`` bytes of the block (8-byte aligned)."""
        start = self._used
        self._used = start + (size + 7) // 8 * 8
        if self._used > self.size:
            raise ValueError(f"a block of {self.size} bytes holds no {size} more")
        return self.view[start : start + size]

    def close(self) -> None:
        """The descriptor closed; the memory goes with the last view of it (rings still
        held by a run's objects keep it until they go)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def ring_bytes(width: int, rows: int) -> int:
    return 8 + 8 * width * rows


class Ring:
    """Rows of ``width`` doubles, ``rows`` of them, in ``memory`` (8 bytes of count first)."""

    def __init__(self, width: int, rows: int, memory: memoryview) -> None:
        self.width = width
        self.rows = rows
        self._count = memory[:8].cast("q")
        self.data = memory[8:].cast("d")

    @property
    def head(self) -> int:
        """Rows written."""
        return int(self._count[0])

    def since(self, seen: int) -> tuple[int, int, list[list[float]]]:
        """The rows written after the first ``seen``: (the new ``seen``, rows lost because
        the writer went round the ring meanwhile, the rows)."""
        head = self.head
        first = max(seen, head - self.rows + 1)  # one row of slack: the one being written
        w = self.width
        out: list[list[float]] = []
        for n in range(first, head):
            i = (n % self.rows) * w
            out.append(self.data[i : i + w].tolist())  # type: ignore[arg-type]  # a view of doubles
        overwritten = self.head - self.rows + 1 - first  # reached again while copied
        if overwritten > 0:
            out = out[overwritten:]
            first += overwritten
        return head, first - seen, out


class Faults:
    """Each axis's last fault text, in ``memory`` (a length and the UTF-8 of each)."""

    def __init__(self, axes: int, memory: memoryview) -> None:
        self.memory = memory
        self.axes = axes

    def set(self, i: int, text: str) -> None:
        raw = text.encode()[:FAULT_BYTES]
        at = i * (FAULT_BYTES + 8)
        self.memory[at + 8 : at + 8 + len(raw)] = raw
        self.memory[at : at + 8] = struct.pack("<q", len(raw))

    def get(self, i: int) -> str:
        at = i * (FAULT_BYTES + 8)
        (n,) = struct.unpack_from("<q", self.memory, at)
        return bytes(self.memory[at + 8 : at + 8 + min(n, FAULT_BYTES)]).decode(errors="replace")


def faults_bytes(axes: int) -> int:
    return axes * (FAULT_BYTES + 8)


class TickRing(Ring):
    """The tick's rows of ``axes``; the one writer is the tick (:meth:`add`)."""

    def __init__(self, axes: list[Axis], block: Block, rows: int = ROWS) -> None:
        self.axes = axes
        self.terms = terms_of(axes)
        super().__init__(row_width(self.terms), rows, block.take(ring_bytes(row_width(self.terms), rows)))
        self.faults = Faults(len(axes), block.take(faults_bytes(len(axes))))
        self._said: list[Any] = [None] * len(axes)  # the fault text each axis last had written
        self._written = 0
        # in lockstep, the MCAP log's reader (its Publisher): the loop has no deadline, so
        # the tick lets it catch up rather than overwrite rows it has not taken (run faster
        # than real time, it lost one row in six); None: a reader that falls behind loses rows
        self.reader: Any = None

    def add(self, loop: ControlLoop, t_in: int, compute: int, latency: int, late: int) -> None:
        """The tick's row (called at its end, after the commands went out)."""
        st = loop.stats
        self._row(t_in, st.ticks, compute, latency, late, st.overruns, st.stalls)

    def final(self, loop: ControlLoop) -> None:
        """A last row after the stop: the states the drives ended in."""
        st = loop.stats
        self._row(loop.clock.ns(), FINAL, 0, 0, 0, st.overruns, st.stalls)

    def _row(
        self, t_in: int, tick: float, compute: int, latency: int, late: int, over: int, stalls: int
    ) -> None:
        n = self._written
        if self.reader is not None and n - self.reader.seen >= self.rows - 2:
            self.reader.publish()  # on the tick's thread: what it has not taken, taken now
        d = self.data
        i = (n % self.rows) * self.width
        d[i] = t_in
        d[i + 1] = tick
        d[i + 2] = compute
        d[i + 3] = latency
        d[i + 4] = late
        d[i + 5] = over
        d[i + 6] = stalls
        i += 7
        for k, axis in enumerate(self.axes):
            ctrl = axis.ctrl
            obs = ctrl.observer
            d[i] = axis.answered if axis.answered is not None and tick != FINAL else -1
            d[i + 1] = ctrl.position
            d[i + 2] = ctrl.r
            d[i + 3] = ctrl.r - ctrl.position
            d[i + 4] = ctrl.torque
            d[i + 5] = axis.applied
            d[i + 6] = obs.x2hat
            d[i + 7] = obs.theta1_hat
            d[i + 8] = obs.theta2_hat
            d[i + 9] = ctrl.excitation.level
            d[i + 10] = STATES.index(axis.state) if axis.state is not None else -1
            i += 11
            terms = ctrl.terms
            if terms is not None:
                for value in terms.estimates:
                    d[i] = value
                    i += 1
            if axis.fault is not self._said[k]:  # a fault's text changes with the state: rarely
                self._said[k] = axis.fault
                self.faults.set(k, str(axis.fault or ""))
        self._written = n + 1
        self._count[0] = n + 1


FRAME = struct.Struct("<dIBB64s")  # timestamp, id, flags, dlc, data
FLAGS = (
    "is_extended_id",
    "is_rx",
    "is_fd",
    "bitrate_switch",
    "error_state_indicator",
    "is_error_frame",
    "is_remote_frame",
)


def frames_bytes(slots: int) -> int:
    return 8 + FRAME.size * slots


class FrameRing:
    """Frames in and out, ``slots`` of them, in ``memory``; the one writer is the port's
    log hook (:meth:`add`)."""

    def __init__(self, memory: memoryview, slots: int = FRAMES) -> None:
        self.slots = slots
        self._count = memory[:8].cast("q")
        self.data = memory[8:]
        self._written = 0

    def add(self, msg: can.Message) -> None:
        n = self._written
        flags = (
            msg.is_extended_id
            | msg.is_rx << 1
            | msg.is_fd << 2
            | msg.bitrate_switch << 3
            | msg.error_state_indicator << 4
            | msg.is_error_frame << 5
            | msg.is_remote_frame << 6
        )
        FRAME.pack_into(
            self.data,
            (n % self.slots) * FRAME.size,
            msg.timestamp,
            msg.arbitration_id,
            flags,
            msg.dlc,
            msg.data,
        )
        self._written = n + 1
        self._count[0] = n + 1

    @property
    def head(self) -> int:
        return int(self._count[0])

    def since(self, seen: int) -> tuple[int, int, list[can.Message]]:
        """As :meth:`Ring.since`, of frames (as python-can's messages)."""
        head = self.head
        first = max(seen, head - self.slots + 1)
        out = []
        for n in range(first, head):
            t, arb, flags, dlc, data = FRAME.unpack_from(self.data, (n % self.slots) * FRAME.size)
            keys = {name: bool(flags >> bit & 1) for bit, name in enumerate(FLAGS)}
            size = 0 if keys["is_remote_frame"] else min(dlc, 64)  # python-can's dlc: the bytes, FD too
            out.append(
                can.Message(timestamp=t, arbitration_id=arb, dlc=dlc, data=data[:size], check=False, **keys)
            )
        overwritten = self.head - self.slots + 1 - first
        if overwritten > 0:
            out = out[overwritten:]
            first += overwritten
        return head, first - seen, out
