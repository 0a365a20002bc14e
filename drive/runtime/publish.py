"""The decoded channels, off the tick's thread, into the run's MCAP traffic log.

A :class:`Publisher` thread wakes every ``PUBLISH_S``, takes the rows the ticks left in the
:class:`~drive.runtime.rings.TickRing`, turns them into JSON messages and gives each to its
sinks: :class:`McapSink`, the channels into the MCAP file whose frames the traffic log
writes itself.  The tick only writes its row; a thread that falls behind loses rows,
counted in :attr:`Publisher.lost`, never the tick's time.  (The live view reads the same
rows in a process of its own: :mod:`drive.runtime.live`.)
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

from drive.runtime.channels import Channels
from drive.runtime.mcap_log import McapWriter
from drive.runtime.rings import Ring

PUBLISH_S = 0.01  # rows and frames go out at least this often: 100 Hz of batches


class Sink(Protocol):
    def add(self, topic: str, log_time: int, data: bytes) -> None: ...

    def close(self) -> None: ...


class McapSink:
    """The decoded channels into the MCAP file ``current()`` is writing (a rotated log's
    newest), each file's channels registered with it."""

    def __init__(self, current: Callable[[], Any], schemas: dict[str, dict[str, Any]]) -> None:
        self.current = current
        self.schemas = schemas
        self._writer: McapWriter | None = None
        self._ids: dict[str, int] = {}

    def add(self, topic: str, log_time: int, data: bytes) -> None:
        writer = self.current()
        if not isinstance(writer, McapWriter):
            return
        if writer is not self._writer:
            self._writer = writer
            self._ids = {t: writer.channel(t, s) for t, s in self.schemas.items()}
        writer.add(self._ids[topic], log_time, data)

    def close(self) -> None:
        pass


class Publisher:
    """Rows of ``ring`` to ``sinks``, on a thread of its own."""

    def __init__(self, ring: Ring, channels: Channels, sinks: list[Sink], period: float = PUBLISH_S) -> None:
        self.ring = ring
        self.channels = channels
        self.sinks = sinks
        self.period = period
        self.seen = ring.head
        self.lost = 0  # rows the ring lost before they were taken (the thread fell behind)
        self.published = 0  # messages given to the sinks
        self.error: str | None = None  # a sink that failed: the run goes on without the channels
        self._stop = threading.Event()
        self._lock = threading.Lock()  # its thread's turns, and the tick's in lockstep (TickRing.reader)
        self._thread = threading.Thread(target=self._run, name="channels", daemon=True)

    def start(self) -> Publisher:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.publish()
        self.publish()

    def publish(self) -> None:
        """What is waiting, to the sinks (the thread calls it; a test may too)."""
        with self._lock:
            self._publish()

    def _publish(self) -> None:
        if self.error is not None:
            return
        try:
            seen, lost, rows = self.ring.since(self.seen)
            self.seen = seen
            self.lost += lost
            for row in rows:
                for topic, t, data in self.channels.messages(row):
                    for sink in self.sinks:
                        sink.add(topic, t, data)
                    self.published += 1
        except Exception as exc:  # a sink's failure ends the channels, not the run
            self.error = f"the decoded channels stopped: {type(exc).__name__}: {exc}"

    def close(self) -> None:
        """The last rows out, then the thread ends."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        for sink in self.sinks:
            sink.close()
