"""The messages of one node of a DBC written for a reference node, with that node's ids."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import load_can_database
from drive.protocol.profile import Frame


class NodeMessages:
    """Messages ``names`` of ``dbc``; subclasses set ``ids`` (name -> id on the bus)."""

    def __init__(
        self, dbc: str | Path, names: tuple[str, ...], what: str, optional: tuple[str, ...] = ()
    ) -> None:
        """``optional``: messages taken where the DBC has them (a later firmware's)."""
        db = load_can_database(dbc)
        self.path = Path(dbc)
        self.messages: dict[str, Any] = {}
        for name in names:
            try:
                self.messages[name] = db.get_message_by_name(name)
            except KeyError:
                raise ConfigError(f"{dbc}: no message {name!r} ({what})") from None
        have = {m.name for m in db.messages}
        self.messages.update({name: db.get_message_by_name(name) for name in optional if name in have})
        self.ids: dict[str, int] = {}
        self.names: dict[int, str] = {}
        self.lenient = False  # take a frame of any length that holds the signals

    def _set_ids(self, ids: dict[str, int]) -> None:
        self.ids = ids
        self.names = {arb: name for name, arb in ids.items()}

    def encode(self, name: str, values: dict[str, Any]) -> Frame:
        return self.ids[name], bytes(self.messages[name].encode(values, strict=False))

    def decode(self, name: str, data: bytes | bytearray) -> dict[str, Any]:
        msg = self.messages[name]
        if len(data) != msg.length:
            needed = max(((s.start + s.length + 7) // 8 for s in msg.signals), default=0)
            if not self.lenient or len(data) < needed:
                expected = f"at least {needed}" if self.lenient else str(msg.length)
                raise FrameError(f"{name} (0x{self.ids[name]:03X}): length {len(data)}, expected {expected}")
            data = bytes(data[: msg.length]).ljust(msg.length, b"\0")
        values: dict[str, Any] = msg.decode(bytes(data), decode_choices=False)
        return values
