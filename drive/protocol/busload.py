"""Bus load of a loop: bits on the wire per frame, and the share of the bus it takes."""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from can.util import dlc2len, len2dlc


class BusFrame(NamedTuple):
    """A frame of the steady traffic: its data bytes, how many a tick, and its kind (a
    plain ``(length, per_tick)`` pair is a classic frame on an 11-bit id)."""

    length: int
    per_tick: float
    extended: bool = False
    fd: bool = False
    brs: bool = False


def frame_bits(dlc: int, extended: bool = False) -> tuple[int, int]:
    """Bits on the wire of a classic CAN frame: (no stuffing, worst case).

    With an 11-bit id, 47 fixed bits (SOF, id, RTR, IDE, r0, DLC, CRC, delimiters, ACK,
    EOF, IFS) plus the data, stuffing over the 34 + 8 dlc bits from SOF to the CRC; a
    29-bit id adds 20 (SRR, its 18 more id bits, r1), so 67 fixed and 54 + 8 dlc stuffed.
    At most one stuff bit per 4 bits after the first.
    """
    fixed, stuffed = (67, 54) if extended else (47, 34)
    base = fixed + 8 * dlc
    return base, base + (stuffed + 8 * dlc - 1) // 4


def fd_frame_bits(length: int, extended: bool = False) -> tuple[int, int]:
    """Bits on the wire of a CAN FD frame carrying ``length`` data bytes, worst-case
    stuffing, as (nominal rate, data phase): the data phase is what a frame with its bit
    rate switch (BRS) set sends at the data bitrate.

    ISO 11898-1:2015's FD frame: at the nominal rate SOF, the 11-bit id, RRS, IDE, FDF, res
    and BRS (17 bits; a 29-bit id adds SRR, IDE and 18 id bits: 36); in the data phase ESI,
    DLC, the data (padded to the next length a DLC gives), the stuff count (4 bits), the CRC
    (17 bits up to 16 bytes, 21 above) with its fixed stuff bits (one before the stuff
    count, then one after every 4 bits: 6 and 7) and the CRC delimiter; at the nominal rate
    again ACK, its delimiter, EOF and IFS (12).  Dynamic stuffing, at most one bit per 4
    after the first, runs from SOF to the end of the data, in both phases.
    """
    padded = dlc2len(len2dlc(length))
    head = 36 if extended else 17
    body = 1 + 4 + 8 * padded
    crc, fixed = (17, 6) if padded <= 16 else (21, 7)
    head_stuff = (head - 1) // 4
    body_stuff = (head + body - 1) // 4 - head_stuff
    return head + head_stuff + 12, body + body_stuff + 4 + crc + fixed + 1


def nominal_bits(length: int, extended: bool, fd: bool, brs: bool, ratio: float = 1.0) -> int:
    """A frame's time on the wire in bits at the nominal rate, no stuffing: a CAN FD
    frame's data phase counts ``ratio`` (nominal over data bit rate) a bit where BRS is set."""
    if not fd:
        return frame_bits(length, extended)[0]
    nominal, data = fd_frame_bits(length, extended)
    return nominal + round(data * (ratio if brs else 1.0))


def worst_bits(frame: tuple[int, float] | BusFrame, ratio: float = 1.0) -> float:
    """A frame's worst-case time on the wire, in bits at the nominal rate (a CAN FD frame's
    data phase counts ``ratio``, nominal over data bit rate, a bit where BRS is set)."""
    f = frame if isinstance(frame, BusFrame) else BusFrame(*frame)
    if not f.fd:
        return frame_bits(f.length, f.extended)[1]
    nominal, data = fd_frame_bits(f.length, f.extended)
    return nominal + data * (ratio if f.brs else 1.0)


def load(
    frames_per_tick: Iterable[tuple[int, float] | BusFrame],
    rate_hz: float,
    axes: int,
    bitrate: float,
    data_bitrate: float | None = None,
) -> float:
    """Worst-case share of the bus: ``frames_per_tick`` holds each frame with how many a
    tick go out; ``data_bitrate``: a CAN FD bus's data phase rate (None: the nominal)."""
    ratio = bitrate / data_bitrate if data_bitrate else 1.0
    bits = sum(worst_bits(f, ratio) * (f[1]) for f in frames_per_tick)
    return axes * bits * rate_hz / bitrate


def warning(share: float, rate_hz: float, axes: int, bitrate: float, limit: float = 0.8) -> str | None:
    """A one-line warning when the loop would take more than ``limit`` of the bus."""
    if share <= limit:
        return None
    verdict = "cannot carry it" if share > 1.0 else f"is above {100 * limit:.0f} %, leaving no margin"
    return (
        f"bus load {100 * share:.0f} % (worst case) for {axes} {'axes' if axes > 1 else 'axis'} at "
        f"{rate_hz:g} Hz on {bitrate / 1e3:g} kbit/s: the bus {verdict}"
    )
