"""Hosting a python-can-remote server so other processes reach the emulator's bus.

Each client that connects gets, inside this process, a python-can bus on the emulator's
own virtual channel; frames cross between them as on one bus.  The server answers the
websocket upgrade and nothing else: python-can-remote's own handler also serves files by
URL path, unchecked, which is not for a torque bus.  It binds 127.0.0.1 unless the
settings say otherwise (and then ``allow_remote`` must say so too).
"""

from __future__ import annotations

import errno
import ipaddress
import socket
import threading
from typing import Any

from drive.errors import ConfigError


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LoopbackServer:
    def __init__(self, host: str, port: int, bus_config: dict[str, Any]) -> None:
        try:
            from can_remote.server import ClientRequestHandler, RemoteServer
        except ImportError as exc:
            raise ImportError(
                "serving the bus to other processes needs python-can-remote: "
                "pip install 'friction-drive[remote]'"
            ) from exc

        class WebsocketOnly(ClientRequestHandler):  # type: ignore[misc]
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                if self.headers.get("Upgrade", "").lower() == "websocket":
                    self.start_websocket()
                else:
                    self.send_error(404)

        try:
            self.server = RemoteServer(host, port, **bus_config)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(f"serve: port {port} on {host} is already in use") from None
            raise ConfigError(f"serve: cannot listen on {host}:{port}: {exc.strerror}") from None
        self.server.RequestHandlerClass = WebsocketOnly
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
