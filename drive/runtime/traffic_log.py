"""CAN traffic logs through python-can's writers, off the tick's thread.

The format follows the file suffix (``.blf``, ``.asc``, ``.log``, ``.csv``, ``.mf4``, ...)
as ``can.Logger`` decides; with ``max_bytes`` the log rotates through
``can.SizedRotatingLogger``.  Frames are queued by the loop and written by a thread, so a
slow disk never delays a command; :meth:`TrafficLog.close` writes every queued frame
before it returns.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import can

_STOP = None


class TrafficLog:
    def __init__(self, path: str | Path, max_bytes: int = 0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer: can.Listener
        if max_bytes > 0:
            self.writer = can.SizedRotatingLogger(base_filename=str(self.path), max_bytes=max_bytes)
        else:
            self.writer = can.Logger(str(self.path))
        self.count = 0
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name="traffic-log", daemon=True)
        self._thread.start()

    def __call__(self, msg: can.Message) -> None:
        self.count += 1
        self._queue.put(msg)

    def _drain(self) -> None:
        while True:
            msg = self._queue.get()
            if msg is _STOP:
                return
            try:
                self.writer.on_message_received(msg)
            except BaseException as exc:  # keep draining; report at close
                self._error = exc

    def close(self) -> None:
        """Write what is queued, then close the file."""
        self._queue.put(_STOP)
        self._thread.join()
        self.writer.stop()
        if self._error is not None:
            raise OSError(f"{self.path}: writing the traffic log failed: {self._error}")

    def __enter__(self) -> TrafficLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
