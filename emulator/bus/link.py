"""The link between the served bus and the emulated drives when they run in a process of
their own (:mod:`emulator.bus.apart`): one Unix stream socket per drive, carrying frames
as fixed-size binary records.

Why apart: the server's thread parses every client's text; in one interpreter, 15
flooding clients kept it busy enough that a drive's thread waited for the GIL past its
watchdog.  In another process the drive keeps its own interpreter, its own scheduling
(SCHED_FIFO where granted) and its clock; the server only forwards its frames.

Both ends are ours, so the link is trusted: no handshake, no rate limit, no text.  A
record is a frame in python-can-remote's binary form (:func:`emulator.bus.remote.binary`):
its stamp (the drive's sample time, which reaches the clients as a frame of the drive's
would), id, length, flags and data (up to 64 bytes, CAN FD).
"""

from __future__ import annotations

import select
import socket
import threading
from collections import deque

import can

from emulator.bus.hub import DRIVE_TX_QUEUE
from emulator.bus.remote import HEAD, binary, from_binary
from emulator.bus.server import Client, Handshake, SocketcandServer

LINK_QUEUE_BYTES = 4 * 2**20  # seconds of a full bus's frames for a drive held up (its catch-up)

pack = binary  # a record: python-can-remote's binary frame (its HEAD, then the data)
unpack = from_binary


class Records:
    """A byte stream cut into records: what is left of a partial one waits for the rest."""

    def __init__(self) -> None:
        self._buf = b""
        self.frames: deque[can.Message] = deque()

    def feed(self, data: bytes) -> None:
        buf = self._buf + data if self._buf else data
        pos, n, head = 0, len(buf), HEAD.size
        while n - pos >= head:
            end = pos + head + buf[pos + 12]  # its length, the HEAD's byte after the id
            if end > n:
                break
            self.frames.append(from_binary(buf, pos))
            pos = end
        self._buf = buf[pos:]


class DriveLink(Client):
    """The server's end of a drive's link: a member of the hub, served by the server's
    thread like a client, but trusted (its frames go on the bus as they come, with the
    transmit queue of a drive)."""

    format = staticmethod(pack)
    tx_queue = DRIVE_TX_QUEUE
    trusted = True

    def __init__(self, server: SocketcandServer, sock: socket.socket, name: str) -> None:
        super().__init__(server, sock, name)
        self.state = Handshake.RAW
        self.queue_bytes = LINK_QUEUE_BYTES
        self._records = Records()

    def deliver(self, msg: can.Message) -> None:
        self.write(pack(msg))  # not the server's text: the clients' formatting is shared

    def take(self, data: bytes) -> None:
        records = self._records
        records.feed(data)
        hub, server = self.server.hub, self.server
        while records.frames:
            if hub.send(records.frames.popleft(), self):
                server.frames_in += 1
            else:  # the drive's transmit queue is full, as its CAN controller's would be
                server.counts["frames_refused"] += 1

    def greet(self) -> None:
        pass

    def goodbye(self, reason: str) -> bytes:
        return b""


def attach(server: SocketcandServer, name: str) -> socket.socket:
    """A link for a drive called ``name``: the server's end joins the bus; the drive's end,
    returned, goes to the drives' process (its file descriptor inherited)."""
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    ours.setblocking(False)
    server.attach(DriveLink(server, ours, name))
    return theirs


class LinkBus(can.BusABC):
    """The drive's end of its link, a python-can bus.  The link's end (the server closed
    it, its process died) sets ``closed``, which the drives' process stops on."""

    def __init__(self, sock: socket.socket, name: str, closed: threading.Event) -> None:
        self._sock = sock
        self._sock.setblocking(True)
        self._records = Records()
        self.closed = closed
        self.channel_info = f"emulator link ({name})"
        super().__init__(channel=name)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.sendall(pack(msg))
        except OSError as exc:
            self.closed.set()
            raise can.CanOperationError(f"the emulator's bus is gone: {exc.strerror}") from None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        frames = self._records.frames
        if not frames and not self.closed.is_set():
            ready = select.select([self._sock], [], [], timeout)[0] if timeout is not None else True
            if ready:
                try:
                    data = self._sock.recv(65536)
                except OSError:
                    data = b""
                if not data:
                    self.closed.set()
                self._records.feed(data)
        return (frames.popleft() if frames else None), False

    def shutdown(self) -> None:
        self._sock.close()
        super().shutdown()
