"""Drive time for a drive that answers each frame with one reply and sends nothing unasked
(MIT mode, moteus): the count of frames sent.

The reply to frame ``n`` is sample ``n``; replies come in order, one to each frame.  A
reply no frame asked for (a second one, a repetition, another sender's, or one later
than the next tick) is refused.  A tick that has no fresh reply polls (:meth:`poll`), and
the reply still owed to an earlier frame is written off from there; one that comes later
still is told from the poll's own reply by its time: a reply cannot come sooner after its
frame than the shortest round trip seen (each frame's send time is told, :meth:`stamp`),
so one that comes sooner after the poll is the earlier frame's, late.  A late one that
cannot be told so takes the poll's place, and the poll's own reply is then refused.  Over the sample that
ends at ``n`` the drive held the newest command it took up to frame ``n - 1``; each
position tells its age where it is younger than ``NO_COMMAND``.  A listener (``drive
monitor``, the replay of a log) counts the frames it sees sent (:meth:`sent`) instead of
those it makes.  Pure: no clock, no bus.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from array import array

import can

from drive.core.timeline import NO_COMMAND
from drive.errors import FrameError
from drive.protocol.profile import DriveProfile, Frame, Position, State

RING = 0xFF  # frames remembered, less one: a reply is at most a few frames behind
ROUND_TRIPS_SEEN = 16  # replies timed before their shortest round trip tells a late one
ENTER, POLL, EXIT, COMMAND, OTHER = "enter", "poll", "exit", "command", "other"  # what a frame is


class OneReplyEach(DriveProfile):
    """The frame count and the replies' places; a protocol adds its frames and replies."""

    hold: int | None = None  # such a drive holds its last command (until its own watchdog)
    polls = True

    def __init__(self, reply_name: str) -> None:
        self.reply_name = reply_name  # how a refused reply is named
        self.counting = True  # False: a listener, which counts the frames it sees (sent())
        self._held = array("q", [-1]) * (RING + 1)  # by frame: the sample its held command answers
        self._held_torque = array("d", [0.0]) * (RING + 1)  # by frame: that command's torque
        self._sent_at = array("d", [0.0]) * (RING + 1)  # by frame: its send time (0: not told)
        self._last = b""
        self.round_trip = math.inf  # s: the shortest from a frame's send to its reply
        self._timed = 0  # replies timed so
        self.late = 0  # replies told late by their time, placed at their own frame
        self._reset()

    def _reset(self) -> None:
        self.frames = -1  # sample of the newest frame sent
        self.replied = -1  # sample of the newest reply taken
        self.floor = 0  # the oldest frame a reply may still answer
        self.cleared_at = -2  # the frame of the newest clear request
        self.enter_at: int | None = None  # the frame that started the drive
        self.exit_at: int | None = None  # the frame that stopped it
        self._said: State | None = None

    def _restart(self) -> None:
        """A new start-up: drive time anew, but right after a clear request whose reply is
        still owed: that reply is then placed at its own frame, and the start-up's after it."""
        if self.cleared_at != self.frames or self.replied >= self.frames:
            self._reset()
            return
        self.enter_at = self.exit_at = None
        self._said = None

    def cleared(self) -> None:
        """The newest frame counted is a clear request (the start-up may follow at once)."""
        self.cleared_at = self.frames

    def _out(self, frame: Frame, kind: str, answers: int | None = None, torque: float = 0.0) -> Frame:
        """A frame to the drive, counted as ``kind``; ``answers``: the sample a command
        answers, ``torque`` its torque as the drive takes it (the drive goes on holding the
        one before through any other frame)."""
        if self.counting:
            self._count(kind, answers, torque)
        return frame

    def _count(self, kind: str, answers: int | None, torque: float = 0.0) -> None:
        if kind == ENTER and self.exit_at is not None:
            self._restart()  # a new start-up
        k = self.frames
        i = (k + 1) & RING
        if kind == COMMAND and answers is not None:
            self._held[i] = answers
            self._held_torque[i] = torque
        elif k >= 0:
            self._held[i] = self._held[k & RING]
            self._held_torque[i] = self._held_torque[k & RING]
        else:
            self._held[i] = -1
            self._held_torque[i] = 0.0
        self.frames = k = k + 1
        self._sent_at[i] = 0.0
        if kind == ENTER and self.enter_at is None:
            self.enter_at = k
        elif kind == POLL:
            self.floor = k
        elif kind == EXIT:
            self.exit_at = k
            self._said = None  # the stop waits to be told the state again

    def listening(self) -> None:
        self.counting = False

    def stamp(self, t: float) -> None:
        if self.frames >= 0:
            self._sent_at[self.frames & RING] = t

    def sent(self, msg: can.Message) -> None:
        if self.counting:
            return
        kind = self.kind(msg)
        if kind is not None:
            self._count(kind, self.replied)
            self.stamp(float(msg.timestamp))

    @abstractmethod
    def kind(self, msg: can.Message) -> str | None:
        """What a frame seen sent to the drive is (``ENTER``, ``POLL``...); None: not one to it."""

    def placed(self, data: bytes | bytearray, t: float) -> int:
        """The sample of a reply received at ``t``, refused where no frame asked for it."""
        n = max(self.replied + 1, self.floor)
        if n > self.replied + 1 and self._timed >= ROUND_TRIPS_SEEN:  # an earlier one written off
            sent = self._sent_at[n & RING]
            if sent and t - sent < 0.5 * self.round_trip:  # too soon for frame n's: n - 1's, late
                n -= 1
                self.late += 1
        if n > self.frames:
            same = bytes(data) == self._last
            raise FrameError(
                f"{self.reply_name}: a reply no frame asked for: "
                + (
                    "a repetition"
                    if same
                    else "another sender's, or the one before came after the next tick (a round trip "
                    "longer than the period: lower rate_hz)"
                ),
                same,
            )
        if n == self.frames and self._sent_at[n & RING]:  # the newest frame's: a round trip
            took = t - self._sent_at[n & RING]
            self._timed += 1
            if took < self.round_trip:
                self.round_trip = took
        return n

    def held_torque(self, n: int) -> float:
        """The torque the drive held after frame ``n`` (0 before any command)."""
        return self._held_torque[n & RING]

    def position(self, value: float, n: int, data: bytes | bytearray, state: State | None) -> Position:
        """The position of a reply placed at ``n``, with its state where it is news (None:
        the reply does not tell it)."""
        self.replied = n
        self._last = bytes(data)
        said = None if state == self._said else state
        self._said = state
        answered = self._held[(n - 1) & RING] if n > 0 else -1
        if answered < 0:  # no command since start-up: no torque
            return Position(value, said, n, NO_COMMAND)
        age = n - 1 - answered  # older than the frame can tell: inferred (the drive holds it)
        return Position(value, said, n, age if age < NO_COMMAND else None)
