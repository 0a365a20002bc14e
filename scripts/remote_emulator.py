"""The emulator behind python-can-remote's websocket server: the benchmark's baseline.

    python -m scripts.remote_emulator CONFIG [--seconds S]

Until the socketcand server replaced it, this is how ``emulator run`` served other
processes: the drive nodes on a python-can ``virtual`` channel, and python-can-remote's
``RemoteServer`` giving each client a bus on the same channel.  It lives here, not in the
package, only so that ``scripts/bench_loop.py`` can measure the new server against it in
the same run.  It answers only the websocket upgrade and binds 127.0.0.1.  It prints
``emulator: serving ws://127.0.0.1:PORT/`` and runs until SIGTERM or SIGINT (or for
``--seconds``).
"""

from __future__ import annotations

import argparse
import signal
import socket
import sys
import threading
from typing import Any

import can
from can_remote.server import ClientRequestHandler, RemoteServer

from drive.settings.emulator import load_emulator_settings
from emulator.drives.node import DriveNode
from scripts._args import parse


class WebsocketOnly(ClientRequestHandler):  # type: ignore[misc]
    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        if self.headers.get("Upgrade", "").lower() == "websocket":
            self.start_websocket()
        else:
            self.send_error(404)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("config", nargs="?", help="the emulator's settings file (default: its defaults)")
    parser.add_argument("--seconds", type=float, help="serve this long, then stop (default: until a signal)")
    args = parse(parser, argv, seconds=0.5)
    settings = load_emulator_settings(args.config)
    settings_bus = {"interface": "virtual", "channel": "remote-baseline"}
    codec = settings.codec
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    server = RemoteServer("127.0.0.1", 0, **settings_bus)
    server.RequestHandlerClass = WebsocketOnly
    accept = server.get_request

    def get_request() -> tuple[socket.socket, Any]:
        sock, address = accept()
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one frame per message
        return sock, address

    server.get_request = get_request
    threading.Thread(target=server.serve_forever, daemon=True).start()
    if args.seconds is not None:
        threading.Timer(args.seconds, stop.set).start()
    bus = can.Bus(**settings_bus)
    node = DriveNode(settings.per_axis()[0], bus, codec, stop=stop)
    print(f"emulator: serving ws://127.0.0.1:{server.server_port}/", flush=True)
    try:
        node.run()
    finally:
        server.shutdown()
        server.server_close()
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
