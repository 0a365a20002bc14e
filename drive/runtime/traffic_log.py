"""CAN traffic logs through python-can's writers, off the tick's thread.

The format follows the file suffix (``.blf``, ``.asc``, ``.log``, ``.csv``, ``.trc``,
``.mf4``, ``.db``, and ``.mcap`` of :mod:`drive.runtime.mcap_log`) as ``can.Logger``
decides; only formats that python-can also reads are accepted, so every log can be
replayed.  With ``max_bytes`` the log rotates through ``can.SizedRotatingLogger``.
Frames are queued by the loop and written by a thread, so a slow disk never delays a
command.  A write that fails (a full disk) is reported once, as :class:`LogFault`, on the
next frame the loop logs, which stops the run safely.  The file is then cut back to the
last flush that reached the disk, so it ends on a whole frame, reads back whole, and
holds exactly :attr:`TrafficLog.logged` frames; the rest are counted as not logged.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
from can.io.logger import MESSAGE_WRITERS
from can.io.player import MESSAGE_READERS

from drive.base.timesource import SYSTEM, TimeSource
from drive.errors import ConfigError, DriveError
from drive.runtime import mcap_log
from drive.runtime.port import TIMESTAMP_WINDOW_S

_STOP = None
mcap_log.register()
FORMATS = tuple(sorted(set(MESSAGE_WRITERS) & set(MESSAGE_READERS)))


class LogFault(DriveError):
    """The traffic log could not be written."""


FD_FORMATS = (
    ".asc",
    ".blf",
    ".log",
    ".mcap",
    ".mf4",
)  # python-can's formats that keep CAN FD frames and flags


def check_log_path(path: str | Path, fd: bool = False) -> Path:
    """Refuse, before anything starts, a log that could not be written or read back
    (``fd``: with its CAN FD frames and their flags)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(
            f"{p}: the suffix picks the log format; expected one of {' '.join(FORMATS)}, got {suffix!r}"
        )
    if fd and suffix not in FD_FORMATS:
        raise ConfigError(
            f"{p}: a {suffix} log drops CAN FD frames or their flags; expected one of {' '.join(FD_FORMATS)}"
        )
    if suffix == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise ConfigError(f"{p}: .mf4 logs need asammdf: pip install 'friction-drive[mf4]'")
    if suffix == mcap_log.SUFFIX:
        mcap_log.need_mcap(p)
    folder = p.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise ConfigError(f"{p}: cannot write there ({folder.name} is not a writable folder)")
    if p.is_dir():
        raise ConfigError(f"{p}: is a folder, not a log file")
    return p


FLUSH_S = 0.05  # the writer's buffers go to the file at least this often
LOCKSTEP_BACKLOG = 10_000  # frames queued for the writer before a lockstep loop waits (a few MiB)


@dataclass(frozen=True)
class _Mark:
    """What one file of the log held on the disk after a flush that succeeded."""

    writer: Any  # the python-can writer of that file
    size: int | None  # its size then; None: nothing of it known to be on the disk
    frames: int  # frames of the whole log (all files) in that size
    blf: tuple[int, int, float | None] | None  # BLF's header counts at that point


class TrafficLog:
    def __init__(
        self,
        path: str | Path,
        max_bytes: int = 0,
        clock: TimeSource = SYSTEM,
        fd: bool = False,
        lockstep: bool = False,
    ) -> None:
        """``fd``: the bus carries CAN FD frames, so the format must keep them; ``lockstep``:
        the loop has no deadline, so it waits for the writer once :data:`LOCKSTEP_BACKLOG`
        frames wait (run faster than real time, it outran MCAP's writer, and the queue grew
        by 34 MiB a minute of drive time); in real time the loop never waits for the log."""
        self.path = check_log_path(path, fd)
        self.clock = clock
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer: can.Listener
            if max_bytes > 0:
                self.writer = can.SizedRotatingLogger(base_filename=str(self.path), max_bytes=max_bytes)
            else:
                self.writer = can.Logger(str(self.path))
                if isinstance(self.writer, can.BLFWriter):
                    # BLF keeps times from its first frame on: a frame received before it (a
                    # kernel's receive stamp, read after the first frame sent) would be written
                    # at that frame's time; the window the port trusts goes before it
                    self.writer.start_timestamp = int((clock.wall() - TIMESTAMP_WINDOW_S) * 1000) / 1000
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot open the traffic log: {exc.strerror or exc}") from None
        self.count = 0  # frames handed to the log
        self.logged = 0  # frames the file holds, set by close()
        self.unlogged = 0  # frames handed that the file does not hold, set by close()
        self.error: str | None = None
        self._reported = False
        self._written = 0  # frames the writer took without an error
        self._mark = _Mark(self.current(), None, 0, None)
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self.lockstep = lockstep
        self._room = threading.Semaphore(LOCKSTEP_BACKLOG) if lockstep else None
        self._thread = threading.Thread(target=self._drain, name="traffic-log", daemon=True)
        self._thread.start()

    def __call__(self, msg: can.Message) -> None:
        self.count += 1
        if self._room is not None:
            self._room.acquire()  # lockstep: the writer is a backlog behind; wait for it
        self._queue.put(msg)
        if self.error is not None and not self._reported:
            self._reported = True
            raise LogFault(f"traffic log {self.path}: {self.error}")

    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = f"writing failed: {type(exc).__name__}: {exc}"

    def _drain(self) -> None:
        flushed = self.clock.ns()
        while True:
            try:
                msg = self._queue.get(timeout=FLUSH_S)
                idle = False
            except queue.Empty:
                idle = True
            now = self.clock.ns()
            if idle or (now - flushed) * 1e-9 >= FLUSH_S:
                self._flush()
                flushed = now
            if idle:
                continue
            if msg is _STOP:
                return
            if self._room is not None:
                self._room.release()  # taken: written or not, it waits no more
            if self.error is not None:
                continue
            before = self.current()
            try:
                self.writer.on_message_received(msg)
            except Exception as exc:  # a full disk, a removed file: reported once
                self._fail(exc)
                continue
            if self.current() is not before:  # rotated: the closed files hold all before this
                self._mark = _Mark(self.current(), None, self._written, None)
            self._written += 1

    def current(self) -> Any:
        return getattr(self.writer, "writer", self.writer)  # a rotating logger's current file

    def _flush(self) -> None:
        """What the writer holds, to the file: a process killed without a word loses at
        most ``FLUSH_S`` of traffic.  BLF packs frames into compressed containers of up to
        128 KiB (seconds of traffic) and writes a container only when full, so its pending
        one is written now, as the writer itself does when it closes."""
        if self.error is not None:
            return
        writer = self.current()
        try:
            if isinstance(writer, mcap_log.McapWriter):  # its chunk being filled, written whole
                self._mark = _Mark(writer, writer.end_chunk(), self._written, None)
                return
            pending = getattr(writer, "_flush", None)  # python-can's BLFWriter
            held: int = getattr(writer, "_buffer_size", 0)
            if pending is not None and held:
                pending()
            file = getattr(writer, "file", None)
            if file is None:
                return
            if pending is not None and held:
                # BLF's header (its start time above all: without it every frame reads back
                # as of 1970) is written only when the file closes; a process killed before
                # that leaves it blank, so it is brought up to date with every container
                end = file.tell()
                file.seek(0)
                writer._write_header(end)
                file.seek(end)
            file.flush()
            if getattr(writer, "_buffer_size", 0) == 0:  # all taken is in the file: a mark
                blf = None
                if pending is not None:
                    blf = (writer.object_count, writer.uncompressed_size, writer.stop_timestamp)
                self._mark = _Mark(writer, os.fstat(file.fileno()).st_size, self._written, blf)
        except Exception as exc:  # a full disk: as a failed write
            self._fail(exc)

    def close(self) -> None:
        """Write what is queued, then close the file; a failure is in :attr:`error`, and
        :attr:`logged` is what the file holds."""
        self._queue.put(_STOP)
        self._thread.join()
        try:
            self.writer.stop()
        except Exception as exc:  # the final flush can fail as the writes did
            self._fail(exc)
        self.logged = self._written if self.error is None else self._cut_back()
        self.unlogged = self.count - self.logged

    def _cut_back(self) -> int:
        """After a failed write: the current file cut to its last mark, its header made
        good; the frames the log then holds."""
        writer = self.current()
        file = getattr(writer, "file", None)
        if file is None:  # a database or MF4 log: what python-can reads back of it
            return self._mark.frames + _count_back(self.path)
        with contextlib.suppress(OSError):  # its buffer cannot be written; the cut drops it
            file.close()  # a writer whose stop failed midway left it open
        path = Path(file.name)
        mark = self._mark
        if mark.writer is not writer or mark.size is None:  # rotated after the last mark
            return mark.frames + _count_back(path)
        try:
            os.truncate(path, mark.size)
            if mark.blf is not None:
                writer.object_count, writer.uncompressed_size, writer.stop_timestamp = mark.blf
                with path.open("r+b") as writer.file:
                    writer._write_header(mark.size)
        except OSError:
            return mark.frames + _count_back(path)
        return mark.frames

    def __enter__(self) -> TrafficLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _count_back(path: Path) -> int:
    """Frames python-can reads from a log file, up to where it stops making sense."""
    count = 0
    try:
        for _ in can.LogReader(str(path)):
            count += 1
    except Exception:  # a torn tail: what came before it is what the file holds
        pass
    return count
