"""The per-tick frames without cantools on the tick path: a layout generated from the DBC.

cantools stays the one reader of the DBC and the codec of every other frame.  For the few
frames that go out or come in every tick, :class:`Layout` takes the cantools ``Message``
at load time and turns its signals, all little-endian (Intel) or all big-endian (Motorola:
MIT-mode motors), into shifts and masks of one integer of the frame in that byte order:
encoding is a few integer operations and one ``int.to_bytes``, decoding one
``int.from_bytes`` and the shifts back (or, where every signal fills whole bytes, one
``struct`` unpack), written out for the message's signals and generated once (as
``collections.namedtuple`` does).  Nothing about a frame is written here by hand;
every layout is checked against cantools' own encode and decode when it is built (and in
a property test), and a message it cannot generate one for (mixed byte orders, multiplexed
signals) raises :class:`LayoutUnsupported` so the caller keeps cantools for it.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

from drive.errors import DriveError, FrameError

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_U64 = struct.Struct("<Q")


PLAIN, SCALED, FLOAT32, FLOAT64 = "plain", "scaled", "float32", "float64"  # how a signal's bits map


class LayoutUnsupported(DriveError, ValueError):
    """The message has a signal this layout cannot express."""


class Layout:
    """``signals`` of ``message``, in that order, as shifts and masks.

    :meth:`encode` takes the physical values in that order (signals not listed are zero),
    :meth:`decode` returns them; both as cantools would, ranges unchecked.
    """

    __slots__ = ("_decode", "_pack", "_specs", "frame_id", "length", "name", "names", "order")

    def __init__(self, message: Any, signals: Sequence[str]) -> None:
        self.name = str(message.name)
        self.frame_id = int(message.frame_id)
        self.length = int(message.length)
        self.names = tuple(signals)
        orders = {message.get_signal_by_name(name).byte_order for name in signals}
        if len(orders) > 1:
            raise LayoutUnsupported(f"{self.name}: a generated layout takes signals of one byte order")
        self.order = "big" if orders == {"big_endian"} else "little"  # of the frame's integer
        specs = []
        for name in signals:
            sig = message.get_signal_by_name(name)
            if sig.multiplexer_ids or sig.is_multiplexer:
                raise LayoutUnsupported(f"{self.name}.{name}: a generated layout takes only plain signals")
            if sig.is_float and sig.length not in (32, 64):
                raise LayoutUnsupported(f"{self.name}.{name}: a float signal of {sig.length} bits")
            if sig.is_float:
                kind = FLOAT32 if sig.length == 32 else FLOAT64
            else:
                kind = PLAIN if sig.scale == 1 and sig.offset == 0 else SCALED  # cantools keeps plain ints
            sign = 1 << (sig.length - 1) if sig.is_signed and not sig.is_float else 0
            specs.append((self._shift(sig), (1 << sig.length) - 1, sign, kind, sig.scale, sig.offset))
        self._specs = tuple(specs)
        self._generate()
        self._check(message)

    def _shift(self, sig: Any) -> int:
        """Where the signal's least significant bit sits in the frame's integer.  A
        big-endian signal's start is its most significant bit, numbered within its byte
        from the least significant (the DBC's sawtooth); the integer counts from the
        frame's last bit."""
        if self.order == "little":
            return int(sig.start)
        msb = 8 * (sig.start // 8) + 7 - sig.start % 8  # from the frame's first bit
        return int(8 * self.length - msb - sig.length)

    def encode(self, values: Sequence[float]) -> bytes:
        raw: int = self._pack(values)  # the generated function itself: one Python call a frame, not two
        return raw.to_bytes(self.length, self.order)  # type: ignore[arg-type]

    def pack(self, values: Sequence[float]) -> int:
        """The frame as one integer, in the message's byte order."""
        raw: int = self._pack(values)
        return raw

    @property
    def packer(self) -> Callable[[Sequence[Any]], int]:
        """:meth:`pack` itself, the generated function (as :attr:`decoder`)."""
        pack: Callable[[Sequence[Any]], int] = self._pack
        return pack

    def decode(self, data: bytes | bytearray) -> tuple[Any, ...]:
        """The signals' values; :class:`FrameError` for a frame of another length."""
        values: tuple[Any, ...] = self._decode(data)
        return values

    @property
    def decoder(self) -> Callable[[bytes | bytearray], tuple[Any, ...]]:
        """:meth:`decode` itself, the generated function: a caller on every frame keeps
        it and saves a call (one Python frame per frame, not two)."""
        decode: Callable[[bytes | bytearray], tuple[Any, ...]] = self._decode
        return decode

    def _generate(self) -> None:
        """Write pack and decode for these signals, their constants in place, and compile
        them once: the tick then runs straight-line integer code, no loop over signals."""
        env: dict[str, Any] = {"f32": _F32, "u32": _U32, "f64": _F64, "u64": _U64}
        args = ", ".join(f"a{i}" for i in range(len(self._specs)))
        packed, unpacked = [], []
        fmt = self._whole_bytes()
        order = sorted(range(len(self._specs)), key=lambda i: self._specs[i][0])  # the struct's
        for i, (start, mask, sign, kind, scale, offset) in enumerate(self._specs):
            env[f"s{i}"], env[f"o{i}"] = scale, offset
            bits = {
                PLAIN: f"int(a{i})",
                SCALED: f"round((a{i} - o{i}) / s{i})",
                FLOAT32: f"u32.unpack(f32.pack(a{i}))[0]",
                FLOAT64: f"u64.unpack(f64.pack(a{i}))[0]",
            }[kind]
            packed.append(f"(({bits}) & {mask:#x}) << {start}")
            if fmt:  # its bytes, from the one struct.unpack of the frame
                unpacked.append(f"w{i} * s{i} + o{i}" if kind is SCALED else f"w{i}")
                continue
            field = f"(raw >> {start}) & {mask:#x}"
            if sign:
                field = f"((({field}) ^ {sign:#x}) - {sign:#x})"  # two's complement, no branch
            unpacked.append(
                {
                    PLAIN: field,
                    SCALED: f"({field}) * s{i} + o{i}",
                    FLOAT32: f"f32.unpack(u32.pack({field}))[0]",
                    FLOAT64: f"f64.unpack(u64.pack({field}))[0]",
                }[kind]
            )
        env["FrameError"] = FrameError
        env["wrong"] = f"{self.name} (0x{self.frame_id:03X}): length {{}}, expected {self.length}"
        env["whole"] = struct.Struct(fmt or "<")
        source = (
            f"def pack(values):\n    {args}, = values\n    return " + " | ".join(packed) + "\n"
            "def decode(data):\n"
            f"    if len(data) != {self.length}:\n"
            "        raise FrameError(wrong.format(len(data)))\n"
            + (
                f"    {', '.join(f'w{i}' for i in order)}, = whole.unpack(data)\n"
                if fmt
                else f"    raw = int.from_bytes(data, '{self.order}')\n"
            )
            + "    return ("
            + ", ".join(unpacked)
            + ",)\n"
        )
        exec(compile(source, f"<layout {self.name}>", "exec"), env)  # our own source, from the DBC
        self._pack = env["pack"]
        self._decode = env["decode"]

    def _whole_bytes(self) -> str:
        """The struct format that unpacks every signal in one call, where each fills whole
        bytes (8, 16, 32 or 64 bits from a byte boundary: telemetry's floats, which are
        otherwise two struct calls each); "" where one does not (then every signal is
        shifted out of the frame as one integer)."""
        if self.order == "big":
            return ""
        codes = {8: "b", 16: "h", 32: "i", 64: "q"}
        fmt, at = "<", 0  # the bytes the format covers so far
        for start, mask, sign, kind, _scale, _offset in sorted(self._specs):
            bits = mask.bit_length()
            if start % 8 or bits not in codes or start < 8 * at:
                return ""
            code = {FLOAT32: "f", FLOAT64: "d"}.get(kind, codes[bits] if sign else codes[bits].upper())
            fmt += "x" * (start // 8 - at) + code
            at = (start + bits) // 8
        return fmt + "x" * (self.length - at)

    def _check(self, message: Any) -> None:
        """Encode and decode probe values both ways; a layout that differs from cantools
        in one bit is refused."""
        for probe in (0.0, 1.0, -1.0, 0.4, 123.456):
            values = []
            for _start, mask, sign, kind, scale, offset in self._specs:
                if kind in (FLOAT32, FLOAT64):
                    values.append(probe)
                    continue
                top = sign - 1 if sign else mask
                bits = int(probe * 7919) % (top + 1) * (-1 if sign and probe < 0 else 1)
                values.append(bits if kind is PLAIN else bits * scale + offset)
            named = dict(zip(self.names, values, strict=True))
            full = {s.name: named.get(s.name, 0) for s in message.signals}
            theirs = bytes(message.encode(full, strict=False, scaling=True))
            ours = self.encode(values)
            if ours != theirs:
                raise LayoutUnsupported(
                    f"{self.name}: generated layout encodes {ours.hex()}, cantools {theirs.hex()}"
                )
            decoded = message.decode(theirs, decode_choices=False)
            mine = self.decode(theirs)
            for name, value in zip(self.names, mine, strict=True):
                if value != decoded[name] or type(value) is not type(decoded[name]):
                    raise LayoutUnsupported(
                        f"{self.name}.{name}: generated layout decodes {value!r}, cantools {decoded[name]!r}"
                    )
