"""The decoded channels, off the tick's thread, to an MCAP log and a live Foxglove view.

A :class:`Publisher` thread wakes every ``PUBLISH_S``, takes the rows the ticks left in the
:class:`~drive.runtime.channels.TickRing` and the frames the port handed it since, turns
them into JSON messages once, and gives each to every sink: :class:`McapSink` (the channels
into the run's MCAP traffic log, whose frames the traffic log writes itself) and
:class:`drive.runtime.live.FoxgloveSink`.  The tick only writes its row; a sink that cannot
keep up loses rows, counted in :attr:`Publisher.lost`, never the tick's time.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, Protocol

import can

from drive.base.timesource import SYSTEM, TimeSource
from drive.runtime.channels import Channels, TickRing
from drive.runtime.mcap_log import FRAME_TOPIC, McapWriter, frame_json, ns

PUBLISH_S = 0.01  # rows and frames go out at least this often: 100 Hz of batches
FRAMES_HELD = 1 << 16  # frames waiting for a live view, at most (the oldest dropped)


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
    """Rows of ``ring`` (and the frames handed to :meth:`frame`, for sinks that show them)
    to ``sinks``, on a thread of its own."""

    def __init__(
        self,
        ring: TickRing,
        channels: Channels,
        sinks: list[Sink],
        frame_sinks: list[Sink] = (),  # type: ignore[assignment]
        clock: TimeSource = SYSTEM,
        period: float = PUBLISH_S,
    ) -> None:
        self.ring = ring
        self.channels = channels
        self.sinks = sinks
        self.frame_sinks = list(frame_sinks)
        self.clock = clock
        self.period = period
        self.seen = ring.head
        self.lost = 0  # rows the ring lost before they were taken (the thread fell behind)
        self.published = 0  # messages given to the sinks
        self.error: str | None = None  # a sink that failed: the run goes on without the channels
        self._frames: deque[can.Message] = deque(maxlen=FRAMES_HELD)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="channels", daemon=True)

    def start(self) -> Publisher:
        self._thread.start()
        return self

    def frame(self, msg: can.Message) -> None:
        """A frame in or out (the port's log hook): kept for the frame sinks."""
        self._frames.append(msg)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.publish()
        self.publish()

    def publish(self) -> None:
        """What is waiting, to the sinks (the thread calls it; a test may too)."""
        if self.error is not None:
            return
        try:
            seen, lost, rows = self.ring.since(self.seen)
            self.seen = seen
            self.lost += lost
            for row in rows:
                self._give(self.channels.messages(row))
            self._give(self.channels.states(round(self.clock.wall() * 1e9)))
            frames = self._frames
            while frames:
                msg = frames.popleft()
                data = frame_json(msg)
                t = ns(msg.timestamp)
                for sink in self.frame_sinks:
                    sink.add(FRAME_TOPIC, t, data)
        except Exception as exc:  # a sink's failure ends the channels, not the run
            self.error = f"the decoded channels stopped: {type(exc).__name__}: {exc}"

    def _give(self, messages: Iterable[tuple[str, int, bytes]]) -> None:
        for topic, t, data in messages:
            for sink in self.sinks:
                sink.add(topic, t, data)
            self.published += 1

    def close(self) -> None:
        """The last rows out, then the thread ends."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        for sink in {id(s): s for s in [*self.sinks, *self.frame_sinks]}.values():
            sink.close()
