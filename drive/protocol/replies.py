"""Drive time for a drive that answers each frame with one reply and sends nothing unasked
(MIT mode, moteus): the count of frames sent.

The reply to frame ``n`` is sample ``n``; replies come in order, one to each frame.  A
reply no frame asked for (a second one, a repetition, another sender's) is refused.  A
tick that has no fresh reply polls (:meth:`poll`), and the reply still owed to an earlier
frame is written off from there, as lost.  It may only be late (a round trip longer than
the period, a host slow to hand it over), so a reply after a poll is placed by what tells:

- its time (each frame's send time is told, :meth:`stamp`): one the bus received before
  the poll went out, or sooner after it than the shortest round trip seen, answers the
  oldest frame still owed;
- the torque it reports, where the protocol has one (MIT mode): a reply reports the
  command held before its frame (:meth:`_off`), so where the frames in flight differ in
  it, the frame it answers is the one whose command it reports.

A reply placed before the poll refutes the write-off: the frames after it are owed in
turn.  A frame written off may still be answered when none is left to answer: such a
reply is counted late and passed over, as many times as frames were written off, and
refused beyond that.  Over the sample that ends at ``n`` the drive held the newest command
it took up to frame ``n - 1``; each position tells its age where it is younger than
``NO_COMMAND``.  A listener (``drive monitor``, the replay of a log) counts the frames it
sees sent (:meth:`sent`) instead of those it makes.  Pure: no clock, no bus.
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
        self.written_off = 0  # frames a reply was placed after, unanswered: their replies may come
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

    def placed(
        self, data: bytes | bytearray, t: float, torque: float | None = None, margin: float = 0.0
    ) -> int:
        """The sample of a reply received at ``t``, refused where no frame asked for it; -1
        where it is the late reply of a frame written off, whose sample has passed.
        ``torque``: the torque the reply reports, where it does, which tells the frame it
        answers where the times cannot (:meth:`_nearer`), by more than ``margin`` N m (its
        measurement's noise)."""
        owed = self.replied + 1
        n = max(owed, self.floor)
        # the stamps tell a reply from one to a frame sent after it only where no reply has
        # come before its frame by them (a bus whose clock is behind ours)
        stamped = self._timed > 0 and self.round_trip > 0.0
        if n > owed:  # an earlier one written off
            sent = self._sent_at[n & RING]
            # received before frame n went out, or sooner after it than any reply came: the
            # oldest one owed (replies come in order)
            if sent and (
                (stamped and t < sent)
                or (self._timed >= ROUND_TRIPS_SEEN and t - sent < 0.5 * self.round_trip)
            ):
                n = owed
        if torque is not None and owed < self.frames:
            n = self._nearer(n, owed, t if stamped else math.inf, torque, margin)
        if n < self.floor:  # one written off came: late, not lost, and those after it are owed in turn
            self.late += 1
            self.floor = n + 1
        if n > owed:
            self.written_off += n - owed  # lost, or late: their replies may come yet
        sent = self._sent_at[n & RING] if n <= self.frames else 0.0
        if n > self.frames or (stamped and sent and t < sent):  # before its frame: an earlier one's
            if self.written_off:  # one written off came after all: late, and its sample has passed
                self.written_off -= 1
                self.late += 1
                return -1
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
        # the newest frame's reply, with none placed by a guess yet: a round trip
        if n == self.frames and not self.written_off and sent:
            took = t - sent
            self._timed += 1
            if took < self.round_trip:
                self.round_trip = took
        return n

    def _off(self, m: int, torque: float) -> float:
        """How far ``torque`` is from what the reply to frame ``m`` reports: the command held
        after frame ``m - 1``, or one on the way to it from the one before."""
        a, b = self._held_torque[(m - 1) & RING], self._held_torque[(m - 2) & RING]
        low, high = (a, b) if a < b else (b, a)
        return low - torque if torque < low else torque - high if torque > high else 0.0

    def _nearer(self, n: int, owed: int, t: float, torque: float, margin: float) -> int:
        """Frame ``n``, or of the frames still owed and sent by ``t`` the one whose reply
        reports ``torque`` nearest, where it is nearer by more than ``margin``: several frames
        in flight (a reply later than a period, or a host that held it) leave the times
        ambiguous, and the torque each reply reports tells them apart, where they differ
        (where they do not, the times decide: ``n``)."""
        best, off = n, self._off(n, torque)
        for m in range(max(owed, self.frames - RING + 2), self.frames + 1):  # those remembered
            if self._sent_at[m & RING] > t:
                break
            d = self._off(m, torque)
            if d < off - margin:
                best, off = m, d
        return best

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
