"""Bits on the wire of CAN and CAN FD frames, counted field by field from ISO 11898-1:2015's
frame formats, in the tests and apart from ``drive.protocol.busload``: the bus's timing
is held to these counts, not to the function that computes it.

Each frame is a list of (field, bits, phase, stuffed): ``phase`` is ``"nominal"`` or
``"data"`` (the FD data phase, at the data bit rate where BRS is set), ``stuffed``
whether the field lies in the dynamically stuffed region (SOF to the end of the data in
FD, SOF to the end of the CRC in classic CAN).  Worst-case dynamic stuffing puts one
stuff bit after the first 5 equal bits and then one after every 4: ``(n - 1) // 4`` for
``n`` stuffed bits.
"""

from __future__ import annotations

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)  # the DLCs' byte counts

Field = tuple[str, int, str, bool]


START: list[Field] = [("SOF", 1, "nominal", True), ("base id", 11, "nominal", True)]
# a 29-bit id's: the 11-bit id's RTR (classic) or RRS (FD) becomes SRR, and 18 bits more follow
EXTENSION: list[Field] = [
    ("SRR", 1, "nominal", True),
    ("IDE", 1, "nominal", True),
    ("id extension", 18, "nominal", True),
]
END: list[Field] = [
    ("ACK slot", 1, "nominal", False),
    ("ACK delimiter", 1, "nominal", False),
    ("EOF", 7, "nominal", False),
    ("IFS", 3, "nominal", False),
]


def classic_fields(length: int, extended: bool) -> list[Field]:
    """A classic data frame (CBFF or CEFF)."""
    if extended:
        control = [
            *EXTENSION,
            ("RTR", 1, "nominal", True),
            ("r1", 1, "nominal", True),
            ("r0", 1, "nominal", True),
        ]
    else:
        control = [("RTR", 1, "nominal", True), ("IDE", 1, "nominal", True), ("r0", 1, "nominal", True)]
    return [
        *START,
        *control,
        ("DLC", 4, "nominal", True),
        ("data", 8 * length, "nominal", True),
        ("CRC", 15, "nominal", True),
        ("CRC delimiter", 1, "nominal", False),
        *END,
    ]


def fd_fields(length: int, extended: bool) -> list[Field]:
    """An FD data frame (FBFF or FEFF) carrying ``length`` bytes, one of ``FD_LENGTHS``.  The
    bit rate switches at BRS's sample point and back at the CRC delimiter's."""
    assert length in FD_LENGTHS, length
    crc = 17 if length <= 16 else 21
    stuff_count = 4  # 3 bits, Gray-coded, and a parity bit
    return [
        *START,
        *(EXTENSION if extended else [("IDE", 1, "nominal", True)]),
        ("RRS", 1, "nominal", True),
        ("FDF", 1, "nominal", True),
        ("res", 1, "nominal", True),
        ("BRS", 1, "nominal", True),
        ("ESI", 1, "data", True),
        ("DLC", 4, "data", True),
        ("data", 8 * length, "data", True),
        ("stuff count", stuff_count, "data", False),
        ("CRC", crc, "data", False),
        # fixed stuff bits: one before the stuff count, then one after every 4 bits of the
        # stuff count and the CRC
        ("fixed stuff bits", 1 + (stuff_count + crc) // 4, "data", False),
        ("CRC delimiter", 1, "data", False),
        *END,
    ]


def worst_stuffing(bits: int) -> int:
    return (bits - 1) // 4 if bits > 0 else 0


def fd_bits(length: int, extended: bool = False) -> tuple[int, int]:
    """(nominal-rate bits, data-phase bits) of an FD frame, worst-case stuffing: the stuff
    bits fall in the phase whose bits they follow."""
    fields = fd_fields(length, extended)
    nominal = sum(bits for _, bits, phase, _ in fields if phase == "nominal")
    data = sum(bits for _, bits, phase, _ in fields if phase == "data")
    head = sum(bits for _, bits, phase, stuffed in fields if stuffed and phase == "nominal")
    stuffed = sum(bits for _, bits, _, stuffed in fields if stuffed)
    head_stuff = worst_stuffing(head)
    return nominal + head_stuff, data + worst_stuffing(stuffed) - head_stuff


def classic_bits(length: int, extended: bool = False) -> tuple[int, int]:
    """(bits without stuffing, worst case) of a classic frame."""
    fields = classic_fields(length, extended)
    total = sum(bits for _, bits, _, _ in fields)
    return total, total + worst_stuffing(sum(bits for _, bits, _, stuffed in fields if stuffed))
