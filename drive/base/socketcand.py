"""python-can's socketcand client, told when its server ends the session.

python-can's client (4.x) reads a connection the server closed as a silent bus (every read
returns nothing, for ever), a server's ``< error TEXT >`` as a frame it cannot parse (a
logged traceback, then a ``CanError`` whose text holds another), and goes on sending into a
closed socket until the kernel says ``EPIPE``.  A controller dropped by the server would
then blame the drive's silence, and believe its zero torque went out.  This subclass says
what happened instead: once the server has ended the session (its error line, or the
socket closed or reset) every read and every send raises :class:`SessionEnded` naming it
(not python-can's ``CanOperationError``, which says a send is worth another try).
"""

from __future__ import annotations

import socket
from typing import Any

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus


class SessionEnded(can.CanError):
    """The socketcand server ended this client's session; nothing more goes through it."""


class SocketcandBus(SocketCanDaemonBus):
    def __init__(self, channel: str, host: str, port: int, **kwargs: Any) -> None:
        super().__init__(channel, host, port, **kwargs)  # type: ignore[no-untyped-call]
        self.ended = ""  # why the server ended the session; "" while it lasts
        # python-can keeps both private; a test fails where a release renames them
        self._sock: socket.socket = vars(self)["_SocketCanDaemonBus__socket"]

    def fileno(self) -> int:
        """The session's socket, for a loop that waits on several buses at once (what
        python-can buffered is read first: a frame already read leaves no mark on it)."""
        return self._sock.fileno()

    def _end(self, why: str) -> None:
        self.ended = why
        raise SessionEnded(why)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.ended:
            raise SessionEnded(self.ended)
        try:
            msg, filtered = super()._recv_internal(timeout)  # type: ignore[no-untyped-call]
        except SessionEnded:
            raise
        except can.CanError:  # a line python-can cannot parse; the server's error line above all
            held: str = vars(self)["_SocketCanDaemonBus__receive_buffer"]
            start = held.find("< error ")
            end = held.find(">", start)
            if start >= 0 and end > start:
                self._end(f"the server ended this connection: {held[start + 8 : end].strip()}")
            self._end(f"the server sent what socketcand does not: {held[:60]!r}")
        if msg is None and self._closed():
            self._end("the server closed the connection")
        return msg, filtered

    def _closed(self) -> bool:
        """Whether the socket is at its end: readable, with nothing to read."""
        try:
            return self._sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # reset
            return True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.ended:
            raise SessionEnded(f"not sent: {self.ended}")
        try:
            super().send(msg, timeout)  # type: ignore[no-untyped-call]
        except OSError as exc:
            self._end(f"the connection to the server is gone ({exc.strerror or exc})")
