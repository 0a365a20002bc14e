"""The per-tick frames without cantools on the tick path: a layout compiled from the DBC.

cantools stays the one reader of the DBC and the codec of every other frame.  For the few
frames that go out or come in every tick, :class:`Layout` takes the cantools ``Message``
at load time and turns its little-endian (Intel) signals into shifts and masks of one
integer: encoding is a few integer operations and one ``int.to_bytes``, decoding one
``int.from_bytes`` and the shifts back.  Nothing about a frame is written here by hand;
every layout is checked against cantools' own encode and decode when it is built (and in
a property test), and a message it cannot compile (big-endian or multiplexed signals)
raises :class:`NotCompilable` so the caller keeps cantools for it.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from drive.errors import FrameError

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_U64 = struct.Struct("<Q")


class NotCompilable(ValueError):
    """The message has a signal this layout cannot express."""


class Layout:
    """``signals`` of ``message``, in that order, as shifts and masks.

    :meth:`encode` takes the physical values in that order (signals not listed are zero),
    :meth:`decode` returns them; both as cantools would, ranges unchecked.
    """

    __slots__ = ("_specs", "frame_id", "length", "name", "names")

    def __init__(self, message: Any, signals: Sequence[str]) -> None:
        self.name = str(message.name)
        self.frame_id = int(message.frame_id)
        self.length = int(message.length)
        self.names = tuple(signals)
        specs = []
        for name in signals:
            sig = message.get_signal_by_name(name)
            if sig.byte_order != "little_endian" or sig.multiplexer_ids or sig.is_multiplexer:
                raise NotCompilable(f"{self.name}.{name}: only little-endian, plain signals compile")
            if sig.is_float and sig.length not in (32, 64):
                raise NotCompilable(f"{self.name}.{name}: a float signal of {sig.length} bits")
            scale, offset = sig.scale, sig.offset
            plain = scale == 1 and offset == 0  # cantools keeps such values integers
            specs.append(
                (
                    sig.start,
                    sig.length,
                    (1 << sig.length) - 1,
                    sig.is_signed,
                    sig.is_float,
                    scale,
                    offset,
                    plain,
                )
            )
        self._specs = tuple(specs)
        self._check(message)

    def encode(self, values: Sequence[float]) -> bytes:
        return self.pack(values).to_bytes(self.length, "little")

    def pack(self, values: Sequence[float]) -> int:
        """The frame as one little-endian integer."""
        raw = 0
        for (start, length, mask, _, is_float, scale, offset, plain), value in zip(
            self._specs, values, strict=True
        ):
            if is_float:
                bits = _U32.unpack(_F32.pack(value))[0] if length == 32 else _U64.unpack(_F64.pack(value))[0]
            else:
                bits = int(value) if plain else round((value - offset) / scale)
            raw |= (bits & mask) << start
        return raw

    def decode(self, data: bytes | bytearray) -> list[Any]:
        if len(data) != self.length:
            raise FrameError(
                f"{self.name} (0x{self.frame_id:03X}): length {len(data)}, expected {self.length}"
            )
        raw = int.from_bytes(data, "little")
        out: list[Any] = []
        for start, length, mask, signed, is_float, scale, offset, plain in self._specs:
            bits = (raw >> start) & mask
            if is_float:
                out.append(
                    _F32.unpack(_U32.pack(bits))[0] if length == 32 else _F64.unpack(_U64.pack(bits))[0]
                )
                continue
            if signed and bits >> (length - 1):
                bits -= 1 << length
            out.append(bits if plain else bits * scale + offset)
        return out

    def _check(self, message: Any) -> None:
        """Encode and decode probe values both ways; a layout that differs from cantools
        in one bit is refused."""
        for probe in (0.0, 1.0, -1.0, 0.4, 123.456):
            values = []
            for _start, length, mask, signed, is_float, scale, offset, plain in self._specs:
                if is_float:
                    values.append(probe)
                    continue
                top = (1 << (length - 1)) - 1 if signed else mask
                bits = int(probe * 7919) % (top + 1) * (-1 if signed and probe < 0 else 1)
                values.append(bits if plain else bits * scale + offset)
            named = dict(zip(self.names, values, strict=True))
            full = {s.name: named.get(s.name, 0) for s in message.signals}
            theirs = bytes(message.encode(full, strict=False, scaling=True))
            ours = self.encode(values)
            if ours != theirs:
                raise NotCompilable(
                    f"{self.name}: compiled layout encodes {ours.hex()}, cantools {theirs.hex()}"
                )
            decoded = message.decode(theirs, decode_choices=False)
            mine = self.decode(theirs)
            for name, value in zip(self.names, mine, strict=True):
                if value != decoded[name]:
                    raise NotCompilable(
                        f"{self.name}.{name}: compiled layout decodes {value!r}, cantools {decoded[name]!r}"
                    )
