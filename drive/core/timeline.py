"""Which torque the drive held over each of its samples, as the controller knows it.

Time is the drive's sample count.  The controller records each command it sends under
the sample it answers; the drive reports, with the feedback of sample ``i + 1``, the age
of the command it applied over ``[i, i + 1]`` (``0``: the answer to ``i``; ``NO_COMMAND``:
none, zero torque).  Where that report was lost with its frame, the torque is inferred
from the drive's rule: the newest command answering one of the last ``hold`` samples, or
zero (``hold=None``: a drive that holds its last command indefinitely).

The loop and the replay of a logged run feed this the same frames, so they compute the
same torques, to the bit.  Pure: no clock, no bus.
"""

from __future__ import annotations

from array import array

from drive.errors import ConfigError, DriveError

NO_COMMAND = 15


class ForeignCommand(DriveError, ValueError):
    """The drive reports applying a command this controller never sent."""


class AppliedTorques:
    """Commands by answered sample and the drive's reports, over a ring of ``size`` samples."""

    __slots__ = ("_cmd_at", "_cmd_torque", "_mask", "_rep_age", "_rep_at", "hold", "inferred", "newest")

    def __init__(self, hold: int | None, size: int = 1 << 15) -> None:
        if hold is not None and not 1 <= hold < NO_COMMAND:
            raise ConfigError(f"a command held over 1 to {NO_COMMAND - 1} samples, got {hold}")
        if size & (size - 1):
            raise ConfigError(f"size must be a power of two, got {size}")
        self.hold = hold
        self._mask = size - 1
        # C arrays: the ring's memory is taken here, whole, not as the run fills it
        self._cmd_at = array("q", [-1]) * size
        self._cmd_torque = array("d", [0.0]) * size
        self._rep_at = array("q", [-1]) * size
        self._rep_age = array("q", [0]) * size
        self.newest = -1  # sample answered by the newest command
        self.inferred = 0  # samples whose torque was inferred (their report was lost)

    def command(self, sample: int, torque: float) -> None:
        """The controller sent ``torque`` in answer to ``sample``."""
        i = sample & self._mask
        self._cmd_at[i] = sample
        self._cmd_torque[i] = torque
        if sample > self.newest:
            self.newest = sample

    def sent(self, sample: int) -> float | None:
        """The command answering ``sample``, if one was sent."""
        i = sample & self._mask
        return self._cmd_torque[i] if self._cmd_at[i] == sample else None

    def report(self, interval: int, age: int, strict: bool = True) -> None:
        """The drive applied, over ``[interval, interval + 1]``, the command ``age`` samples old.

        Raises:
            ForeignCommand: no command of ours answers ``interval - age`` (with ``strict``;
                else the report is dropped and the torque inferred, as for a lost one).
        """
        if age != NO_COMMAND and self.sent(interval - age) is None:
            if not strict:
                return
            raise ForeignCommand(
                f"the drive applied a command answering sample {interval - age}, which this "
                "controller did not send"
            )
        i = interval & self._mask
        self._rep_at[i] = interval
        self._rep_age[i] = age

    def reported(self, interval: int) -> float | None:
        """The torque over ``[interval, interval + 1]`` if the drive reported it."""
        i = interval & self._mask
        if self._rep_at[i] != interval:
            return None
        age = self._rep_age[i]
        if age == NO_COMMAND:
            return 0.0
        torque = self.sent(interval - age)
        return 0.0 if torque is None else torque

    def held(self, interval: int) -> float:
        """The torque over ``[interval, interval + 1]``: reported, else inferred."""
        torque = self.reported(interval)
        if torque is not None:
            return torque
        self.inferred += 1
        newest = min(self.newest, interval)
        oldest = -1 if self.hold is None else interval - self.hold
        mask = self._mask
        for a in range(newest, max(oldest, newest - mask), -1):
            if self._cmd_at[a & mask] == a:
                return self._cmd_torque[a & mask]
        return 0.0

    def torque_sum(self, start: int, end: int) -> float:
        """Sum of the torques held over the samples from ``start`` to ``end`` (exclusive)."""
        if end == start + 1:
            return self.held(start)
        total = 0.0
        for i in range(start, end):
            total += self.held(i)
        return total
