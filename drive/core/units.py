"""Units and number formats that the core and the protocol layer share (pure).

- :data:`TWO_PI`: radians per revolution;
- :func:`round_to_step`: a value as a drive decodes a fixed-point signal of that step;
- :func:`float32`: a value as a drive decodes an IEEE single.
"""

from __future__ import annotations

import math
import struct

TWO_PI = 2.0 * math.pi
_F32 = struct.Struct("<f")


def round_to_step(value: float, step: float) -> float:
    """``value`` rounded to the nearest multiple of ``step`` (ties up), as a drive decodes it."""
    return math.floor(value / step + 0.5) * step


def float32(x: float) -> float:
    """``x`` as an IEEE single, as the drive decodes a float32 signal."""
    return float(_F32.unpack(_F32.pack(x))[0])
