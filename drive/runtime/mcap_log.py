"""MCAP traffic logs for python-can: :class:`McapWriter` and :class:`McapReader`.

python-can finds them by the suffix ``.mcap`` (the entry points ``can.io.message_writer``
and ``can.io.message_reader`` of this package, and :func:`register` for a source tree), so
``can.Logger``, ``can.LogReader`` and every tool built on them write and read MCAP as they
do BLF.  Each frame is one JSON message on the topic ``/can`` (:data:`FRAME_SCHEMA`), its
log time the frame's timestamp in ns; the exact timestamp is in the message too, so a frame
reads back as it was written, to the bit.  A run adds its decoded channels
(:meth:`McapWriter.channel`) and its settings and summary as metadata to the same file.

Messages are packed into zstd-compressed chunks, and :meth:`McapWriter.end_chunk` writes the
one being filled: the traffic log calls it every 50 ms, so a process killed without a word
leaves a file whose chunks up to then read back (:class:`McapReader` reads up to a torn
tail).  The ``mcap`` package is imported only when an MCAP file is opened: python-can loads
these classes for every log it opens, whatever its format.
"""

from __future__ import annotations

import json
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
from can.io.generic import MessageReader, SizedMessageWriter

from drive.base.version import VERSION
from drive.errors import ConfigError

SUFFIX = ".mcap"
FRAME_TOPIC = "/can"
PROFILE = ""  # no ROS profile: JSON channels, which Foxglove and PlotJuggler open as they are
LIBRARY = f"friction-drive {VERSION}"
CHUNK_BYTES = 1 << 20  # a chunk is written when this full, or at end_chunk()

FRAME_SCHEMA: dict[str, Any] = {
    "title": "drive.CanFrame",
    "description": "One CAN frame in or out, as python-can's Message holds it",
    "type": "object",
    "properties": {
        "timestamp": {"type": "number", "description": "s, the bus's receive or send time"},
        "channel": {"type": ["string", "integer", "null"], "description": "the bus it was on"},
        "id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF},
        "extended": {"type": "boolean", "description": "a 29-bit id"},
        "rx": {"type": "boolean", "description": "received (false: sent by this controller)"},
        "fd": {"type": "boolean"},
        "brs": {"type": "boolean", "description": "CAN FD bit rate switch"},
        "esi": {"type": "boolean", "description": "CAN FD error state indicator"},
        "error": {"type": "boolean", "description": "an error frame"},
        "remote": {"type": "boolean", "description": "a remote frame"},
        "dlc": {"type": "integer", "minimum": 0, "maximum": 64},
        "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}},
    },
    "required": ["timestamp", "id", "extended", "rx", "fd", "dlc", "data"],
}


def need_mcap(path: str | Path) -> None:
    """One line where the ``mcap`` package is missing."""
    import importlib.util

    if importlib.util.find_spec("mcap") is None:
        raise ConfigError(f"{path}: .mcap logs need the mcap package: pip install 'friction-drive[mcap]'")


_FRAME = (
    '{"timestamp":%r,"channel":%s,"id":%d,"extended":%s,"rx":%s,"fd":%s,"brs":%s,"esi":%s,'
    '"error":%s,"remote":%s,"dlc":%d,"data":%r}'
)
_BOOL = ("false", "true")


def frame_json(msg: can.Message) -> bytes:
    """``msg`` as the JSON of :data:`FRAME_SCHEMA` (one format: twice as fast as json.dumps
    of a dict, on every frame of a run)."""
    channel = msg.channel
    said = (
        "null" if channel is None else str(channel) if isinstance(channel, int) else json.dumps(str(channel))
    )
    return (
        _FRAME
        % (
            msg.timestamp,
            said,
            msg.arbitration_id,
            _BOOL[msg.is_extended_id],
            _BOOL[msg.is_rx],
            _BOOL[msg.is_fd],
            _BOOL[msg.bitrate_switch],
            _BOOL[msg.error_state_indicator],
            _BOOL[msg.is_error_frame],
            _BOOL[msg.is_remote_frame],
            msg.dlc,
            list(msg.data),
        )
    ).encode()


def frame_from_json(data: bytes) -> can.Message:
    body = json.loads(data)
    return can.Message(
        timestamp=body["timestamp"],
        channel=body.get("channel"),
        arbitration_id=body["id"],
        is_extended_id=body["extended"],
        is_rx=body["rx"],
        is_fd=body["fd"],
        bitrate_switch=body.get("brs", False),
        error_state_indicator=body.get("esi", False),
        is_error_frame=body.get("error", False),
        is_remote_frame=body.get("remote", False),
        dlc=body["dlc"],
        data=bytes(body["data"]),
        check=False,
    )


def ns(seconds: float) -> int:
    return max(0, round(seconds * 1e9))


class McapWriter(SizedMessageWriter):
    """Frames to ``/can`` of an MCAP file, and whatever channels the run adds; every
    method may be called from any thread (one lock)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        need_mcap(file)
        from mcap.writer import CompressionType, Writer

        self.file = open(file, "wb") if isinstance(file, (str, Path)) else file  # noqa: SIM115
        self._lock = threading.Lock()
        self._writer = Writer(self.file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(PROFILE, LIBRARY)
        self._frames = self.channel(FRAME_TOPIC, FRAME_SCHEMA)
        self._finished = False

    def channel(self, topic: str, schema: dict[str, Any]) -> int:
        """A JSON channel with its JSON Schema; its id for :meth:`add`."""
        with self._lock:
            sid = self._writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema, separators=(",", ":")).encode()
            )
            return int(self._writer.register_channel(topic, "json", sid))

    def add(self, channel: int, log_time: int, data: bytes) -> None:
        with self._lock:
            self._writer.add_message(channel, log_time, data, log_time)

    def on_message_received(self, msg: can.Message) -> None:
        self.add(self._frames, ns(msg.timestamp), frame_json(msg))

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record: each value as its JSON (MCAP's metadata maps strings to strings)."""
        text = {k: v if isinstance(v, str) else json.dumps(v, default=str) for k, v in values.items()}
        with self._lock:
            self._writer.add_metadata(name, text)

    def end_chunk(self) -> int:
        """The chunk being filled written and flushed; the file's size then."""
        with self._lock:
            if self._finished:
                return int(self.file.tell())
            self._writer.flush()  # type: ignore[no-untyped-call]
            return int(self.file.tell())

    def file_size(self) -> int:
        return int(self.file.tell())

    def stop(self) -> None:
        with self._lock:
            if not self._finished:
                self._finished = True
                self._writer.finish()  # type: ignore[no-untyped-call]
        self.file.close()


MAGIC = b"\x89MCAP0\r\n"


class NotMcap(Exception):
    """A file that does not begin as an MCAP file does."""


class McapReader(MessageReader):
    """The frames of ``/can`` in an MCAP file, in the order written, up to a torn tail
    (a run killed mid-write)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        need_mcap(file)
        self.file = open(file, "rb") if isinstance(file, (str, Path)) else file  # noqa: SIM115
        start = self.file.read(len(MAGIC))
        if not MAGIC.startswith(start):  # shorter: a file its writer has not flushed yet, empty
            self.file.close()
            raise NotMcap(f"expected an MCAP file (magic {MAGIC[:5]!r}), got {start!r}")
        self.file.seek(0)

    def __iter__(self) -> Iterator[can.Message]:
        if self.file.read(len(MAGIC)) == MAGIC:
            self.file.seek(0)
            for _, _, data in messages(self.file, FRAME_TOPIC):
                yield frame_from_json(data)
        self.stop()

    def stop(self) -> None:
        self.file.close()


def messages(file: Any, *topics: str) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time in ns, data) of every message on ``topics`` (all where none), in file order, up to
    a torn tail."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    reader = NonSeekingReader(file)
    wanted = list(topics) or None
    try:
        for _, channel, message in reader.iter_messages(wanted, log_time_order=False):
            yield channel.topic, message.log_time, message.data
    except (McapError, EOFError, ValueError, struct.error) as exc:  # a torn tail: what came before stands
        if isinstance(exc, McapError) and "magic" in str(exc).lower():
            raise
        return


def register() -> None:
    """python-can's suffix maps, where this package's entry points are not installed (a
    source tree on ``sys.path``)."""
    from can.io.logger import MESSAGE_WRITERS
    from can.io.player import MESSAGE_READERS

    MESSAGE_WRITERS.setdefault(SUFFIX, McapWriter)
    MESSAGE_READERS.setdefault(SUFFIX, McapReader)
