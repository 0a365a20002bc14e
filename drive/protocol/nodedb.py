"""The messages of one node of a DBC written for a reference node, with that node's ids."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools

from drive.errors import ConfigError, FrameError
from drive.protocol.profile import Frame


class NodeMessages:
    """Messages ``names`` of ``dbc``; subclasses set ``ids`` (name -> id on the bus)."""

    def __init__(self, dbc: str | Path, names: tuple[str, ...], what: str) -> None:
        try:
            db = cantools.database.load_file(str(dbc), strict=True)
        except FileNotFoundError:
            raise ConfigError(f"{dbc}: DBC file not found") from None
        except Exception as exc:  # cantools raises several parser error types
            raise ConfigError(f"{dbc}: not a valid DBC file: {exc}") from None
        if not isinstance(db, cantools.database.can.Database):
            raise ConfigError(f"{dbc}: not a CAN database")
        self.path = Path(dbc)
        self.messages: dict[str, Any] = {}
        for name in names:
            try:
                self.messages[name] = db.get_message_by_name(name)
            except KeyError:
                raise ConfigError(f"{dbc}: no message {name!r} ({what})") from None
        self.ids: dict[str, int] = {}
        self.names: dict[int, str] = {}

    def _set_ids(self, ids: dict[str, int]) -> None:
        self.ids = ids
        self.names = {arb: name for name, arb in ids.items()}

    def encode(self, name: str, values: dict[str, Any]) -> Frame:
        return self.ids[name], bytes(self.messages[name].encode(values, strict=False))

    def decode(self, name: str, data: bytes | bytearray) -> dict[str, Any]:
        msg = self.messages[name]
        if len(data) != msg.length:
            raise FrameError(f"{name} (0x{self.ids[name]:03X}): length {len(data)}, expected {msg.length}")
        values: dict[str, Any] = msg.decode(bytes(data), decode_choices=False)
        return values
