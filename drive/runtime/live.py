"""A live view of the run in Foxglove (or Lichtblick), over the Foxglove WebSocket protocol.

``foxglove-sdk`` serves the decoded channels (:mod:`drive.runtime.channels`) and every frame
(``/can``) on ``HOST:PORT``, 127.0.0.1:8765 unless another is asked for by name.  The SDK
keeps a bounded queue for each client and drops its oldest messages when a client reads too
slowly (and disconnects one whose control queue fills), so a slow or vanished client costs
the run nothing: the :class:`~drive.runtime.publish.Publisher` thread hands messages over
and goes on.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

from drive.errors import ConfigError
from drive.runtime.mcap_log import FRAME_SCHEMA, FRAME_TOPIC
from drive.settings.address import is_loopback, parse_address

BACKLOG = 4096  # messages queued per client before its oldest are dropped


def need_sdk() -> None:
    if importlib.util.find_spec("foxglove") is None:
        raise ConfigError(
            "foxglove: the live view needs foxglove-sdk: pip install 'friction-drive[foxglove]'"
        )


class FoxgloveSink:
    """A Foxglove WebSocket server with a JSON channel for each topic."""

    def __init__(self, address: str, name: str = "friction-drive") -> None:
        need_sdk()
        import foxglove

        self._sdk = foxglove

        host, port = parse_address(address)
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self.context, message_backlog_size=BACKLOG
            )
        except RuntimeError as exc:  # the SDK's FoxgloveError: a port in use, a host not ours
            raise ConfigError(
                f"foxglove: cannot serve on {host}:{port}: {str(exc).split(': ', 1)[-1]}"
            ) from None
        self.host, self.port = host, int(self.server.port)
        self.channels: dict[str, Any] = {}
        self._stopped = False

    @classmethod
    def serve(cls, address: str, say: Callable[[str], None], warn: Callable[[str], None]) -> FoxgloveSink:
        """The server on ``address``, said where it listens; a host beyond loopback warned of."""
        host, _ = parse_address(address)
        if not is_loopback(host):
            warn(f"foxglove: serving on {host}, beyond this machine: whoever reaches it sees the run")
        live = cls(address)
        say(f"foxglove: serving ws://{live.host}:{live.port}")
        return live

    def declare(self, schemas: dict[str, dict[str, Any]]) -> None:
        """A JSON channel for each topic, with its JSON Schema (and the frames')."""
        for topic, schema in {FRAME_TOPIC: FRAME_SCHEMA, **schemas}.items():
            self.channels[topic] = self._sdk.Channel(
                topic, schema=schema, message_encoding="json", context=self.context
            )

    def add(self, topic: str, log_time: int, data: bytes) -> None:
        self.channels[topic].log(data, log_time=log_time)

    def close(self) -> None:
        if not self._stopped:
            self._stopped = True
            self.server.stop()
