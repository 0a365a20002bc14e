"""Hosting a python-can-remote server so other processes reach the emulator's bus.

Each client that connects gets, inside this process, a python-can bus on the emulator's
own virtual channel; frames cross between them as on one bus.  The server binds
127.0.0.1 unless the configuration names another address.
"""

from __future__ import annotations

import socket
import threading
from typing import Any


class LoopbackServer:
    def __init__(self, host: str, port: int, bus_config: dict[str, Any]) -> None:
        try:
            from can_remote import RemoteServer
        except ImportError as exc:
            raise ImportError(
                "serving the bus to other processes needs python-can-remote: "
                "pip install 'friction-drive[remote]'"
            ) from exc
        self.server = RemoteServer(host, port, **bus_config)
        accept = self.server.get_request

        def get_request() -> tuple[socket.socket, Any]:
            # one frame per websocket message: Nagle's algorithm would hold each one back
            sock, address = accept()
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return sock, address

        self.server.get_request = get_request
        self.host = host
        self.port = int(self.server.server_port)
        self._thread = threading.Thread(target=self.server.serve_forever, name="can-remote", daemon=True)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def start(self) -> LoopbackServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(timeout=2.0)
