"""AUTOSAR E2E profile 2: the CRC, the counter check, the state machine.

- :func:`profile2_crc` is the CRC8H2F of profile 2 (over the frame after its first byte,
  then the message's data id), as ``cantools.autosar.compute_profile2_crc`` computes it,
  with crcmod-plus's C core: 0.3 us a frame here, against about 6 us.

- :class:`CounterCheck` classifies each frame's 4-bit counter as profile 2 does: ``OK``
  (advanced by one), ``OK_SOME_LOST`` (by 2 to ``max_delta``: frames were lost),
  ``REPEATED`` (the same counter, the same content) or ``WRONG_SEQUENCE`` (further, or
  old).  One pattern it names apart, ``INTERLEAVED``: the same counter with other
  content, or a counter that goes back into the counters a jump skipped.  One sender on
  CAN never does either (its frames on one id go out in order, and a lost one does not
  come back), so two senders are on the stream; both sides stop at once on it, the drive
  on the command stream and the controller on the drive's feedback and status.
- :class:`E2EWindow` is the state machine over those results: the last ``window`` checks of
  one message; more than ``max_errors`` errors (a CRC failure, a wrong sequence) among them
  and the stream is invalid for good: the receiver goes to its safe state.
"""

from __future__ import annotations

from enum import Enum

import crcmod

from drive.errors import ConfigError

# CRC-8/AUTOSAR (CRC8H2F): poly 0x2F, register 0xFF, no reflection, final xor 0xFF; crcmod
# takes the initial value with the final xor already applied
_crc8h2f = crcmod.mkCrcFun(0x12F, initCrc=0x00, rev=False, xorOut=0xFF)


def profile2_crc(frame: bytes | bytearray, data_id: bytes) -> int:
    """The profile 2 CRC of ``frame`` (byte 0, the CRC itself, left out) with ``data_id``,
    one byte."""
    return int(_crc8h2f(frame[1:] + data_id))


class Profile2Crc:
    """:func:`profile2_crc` of one message's data id, for its per-tick frames.

    A CRC continues from a previous result (``crc(a + b) == crc(b, crc(a))``), so the
    data id's last step is a table of the 256 CRCs before it, built once: a frame then
    costs one pass of the C core over its payload and one lookup, no concatenation.
    """

    __slots__ = ("_after_id",)

    def __init__(self, data_id: int) -> None:
        id_byte = bytes((data_id,))
        self._after_id = tuple(int(_crc8h2f(id_byte, crc)) for crc in range(256))

    def of_payload(self, payload: bytes | bytearray) -> int:
        """The CRC of a frame whose bytes after byte 0 are ``payload``."""
        return self._after_id[_crc8h2f(payload)]


class E2EStatus(Enum):
    OK = "ok"
    OK_SOME_LOST = "ok, some lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong sequence"
    INTERLEAVED = "interleaved"  # two senders on one stream: see CounterCheck
    ERROR = "error"  # CRC mismatch, wrong length, a value outside its table

    @property
    def accepted(self) -> bool:
        return self in (E2EStatus.OK, E2EStatus.OK_SOME_LOST)

    @property
    def is_error(self) -> bool:
        """Counted against the window (a repetition is discarded, not counted)."""
        return self in (E2EStatus.WRONG_SEQUENCE, E2EStatus.INTERLEAVED, E2EStatus.ERROR)


# the members as module names: an Enum member read from its class costs a lookup through
# the enum's type (about 0.1 us on CPython 3.11), and these are read on every frame
OK, OK_SOME_LOST, REPEATED = E2EStatus.OK, E2EStatus.OK_SOME_LOST, E2EStatus.REPEATED
WRONG_SEQUENCE, INTERLEAVED = E2EStatus.WRONG_SEQUENCE, E2EStatus.INTERLEAVED


class CounterCheck:
    """Profile 2's check of a 4-bit rolling counter against the last accepted one.

    ``lost`` counts the frames skipped by accepted counters; ``jump`` is how far the last
    accepted counter advanced, so that a counter going back into what it skipped is seen.
    """

    __slots__ = ("jump", "last", "last_data", "lost", "max_delta")

    def __init__(self, max_delta: int = 3) -> None:
        if not 1 <= max_delta <= 14:
            raise ConfigError(f"max_delta must be between 1 and 14, got {max_delta}")
        self.max_delta = max_delta
        self.last: int | None = None
        self.last_data = b""
        self.lost = 0
        self.jump = 1

    def reset(self) -> None:
        """Accept the next counter as the first (a new session)."""
        self.last = None
        self.jump = 1

    def check(self, counter: int, data: bytes = b"") -> E2EStatus:
        """The status of a frame whose CRC passed; accepted frames update the state."""
        last = self.last
        if last is None:
            self.last, self.last_data = counter, data
            return OK
        delta = (counter - last) & 0xF
        if delta == 0:
            return REPEATED if data == self.last_data else INTERLEAVED
        if delta > self.max_delta:
            back = 16 - delta
            return INTERLEAVED if back < self.jump else WRONG_SEQUENCE
        self.lost += delta - 1
        self.last, self.last_data, self.jump = counter, data, delta
        return OK if delta == 1 else OK_SOME_LOST

    def describe(self, counter: int) -> str:
        """Why ``counter`` was judged INTERLEAVED, in words."""
        if counter == self.last:
            return f"counter {counter} again with other content"
        return f"counter {counter} after {self.last}, which jumped {self.jump}: a skipped one came back"


class E2EWindow:
    """The E2E state machine of one received message, over its last ``window`` checks.

    Invalid is latched: once more than ``max_errors`` of the last ``window`` checks were
    errors, :attr:`valid` stays false until :meth:`reset` (a cleared fault, a new session).
    """

    __slots__ = ("_bits", "_mask", "max_errors", "valid", "window")

    def __init__(self, window: int = 16, max_errors: int = 4) -> None:
        if not 1 <= window <= 64 or not 0 <= max_errors < window:
            raise ConfigError(f"E2E window {window} with {max_errors} errors allowed is not a window")
        self.window = window
        self.max_errors = max_errors
        self._mask = (1 << window) - 1
        self._bits = 0
        self.valid = True

    def reset(self) -> None:
        self._bits = 0
        self.valid = True

    def record(self, status: E2EStatus) -> bool:
        """Take one check's result; False once the stream is invalid."""
        if status is REPEATED:
            return self.valid
        error = status is not OK and status is not OK_SOME_LOST  # status.is_error
        self._bits = ((self._bits << 1) | error) & self._mask
        if error and self._bits.bit_count() > self.max_errors:
            self.valid = False
        return self.valid

    @property
    def in_window(self) -> int:
        return self._bits.bit_count()
