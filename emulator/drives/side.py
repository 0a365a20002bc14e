"""The emulated drive's side of a protocol: frames in as actions, state out as frames.

The drive node (:mod:`emulator.drives.node`) keeps the state machine, watchdog, plant, encoder
and fault injection; a protocol only translates.  An :class:`Action` is a torque command
(``Act.TORQUE``, N m, the sample answered or None), a request (``Act.ENABLE | DISABLE |
CLEAR_FAULT | ESTOP``), or ``Act.OTHER`` for a valid frame addressed to the drive that
asks for nothing.  A frame that must fault the drive (a second sender, a stream that lost its integrity)
raises :class:`FaultRequest`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from enum import Enum
from typing import NamedTuple

import can

from drive.errors import FrameError
from drive.protocol.profile import Frame
from drive.protocol.states import ControlCommand, DriveState, FaultCode


class Act(str, Enum):
    """What a frame asks of the drive (the requests by the built-in DBC's table names)."""

    TORQUE = "torque"
    SYNC = "sync"
    OTHER = "other"  # a valid frame for the drive that asks for nothing
    ENABLE = "Enable"
    DISABLE = "Disable"
    CLEAR_FAULT = "ClearFault"
    ESTOP = "EmergencyStop"


class Action(NamedTuple):
    """What a frame asks of the drive: ``what``; a torque command's ``torque`` (N m) and
    the sample it ``answers`` where the protocol says (else ``None``)."""

    what: Act
    torque: float = 0.0
    answers: int | None = None


# read on every frame: the members as module names (a read through the enum's type costs
# about 0.1 us on CPython 3.11), and the record made from a tuple in its field order
# without Action's Python-level __new__
TORQUE, SYNC, OTHER = Act.TORQUE, Act.SYNC, Act.OTHER
# the built-in drive's requests, by the controller's own names of them
REQUESTS = {
    ControlCommand.NONE: Act.OTHER,
    ControlCommand.ENABLE: Act.ENABLE,
    ControlCommand.DISABLE: Act.DISABLE,
    ControlCommand.CLEAR_FAULT: Act.CLEAR_FAULT,
    ControlCommand.EMERGENCY_STOP: Act.ESTOP,
}
new_record = tuple.__new__


class FaultRequest(FrameError):
    """A refused frame that must also fault the drive, with the fault code ``fault``."""

    def __init__(self, message: str, fault: FaultCode) -> None:
        super().__init__(message)
        self.fault = fault


class DriveSide(ABC):
    #: whether any valid frame to the drive feeds its watchdog (ODrive), or only commands
    any_frame_feeds_watchdog = False
    #: whether the controller's SYNC clocks the drive (CiA 402): then ``Action(Act.SYNC)``
    #: is one sample, and state reaches the controller in the next feedback only
    sync_driven = False
    #: whether each frame to the drive owes one reply, its only feedback (MIT mode): in
    #: lockstep a frame to the enabled drive ends a sample
    command_clocked = False
    #: whether the protocol's own ids are 29-bit (moteus's commands)
    extended = False
    owed = False  # a reply owed (command-clocked sides)
    #: whether the drive says a new state at once (else in its next status, on its timer)
    status_on_change = True
    #: whether :meth:`status` is asked every sample for the frames its own timers send
    #: then (else all of them every ``status_every`` samples)
    own_timers = False
    #: whether the watchdog's expiry zeroes the command and leaves the drive enabled, with
    #: no fault (Katz's MIT-mode firmware), instead of faulting it
    watchdog_zeroes = False
    #: whether the watchdog runs in Disabled too (ODrive 0.5.6)
    watchdog_always = False
    #: whether the drive limits the torque by itself (:meth:`limited`)
    limits = False
    overspeed = False  # set by limited(): the drive disarms
    #: the torque the drive measured over the last sample (N m; the node sets it)
    measured = 0.0
    #: whether the drive watches its bus by its own clock (:meth:`watch`, :attr:`now`)
    watches = False
    now: Callable[[], float]  # its clock, s (the node sets it)
    timed = False  # whether it runs in real time, where what it watches is timed

    #: samples a command applies over after the one it answers (None: until the watchdog)
    hold: int | None = None

    @abstractmethod
    def action(self, msg: can.Message, sample: int) -> Action | None:
        """What a frame asks of the drive, now at ``sample``; ``None`` if it is not for the drive.

        Raises:
            FrameError: a frame for the drive that fails its checks.
        """

    @abstractmethod
    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        """The position frame of ``sample`` (``applied``: the torque applied over the sample
        that ended, the command ``age`` samples old); ``None`` if the drive sends none now."""

    @abstractmethod
    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        """The state frames (none where the feedback frame carries the state); ``sample``
        -1 for all of them at once, else (:attr:`own_timers`) those due at ``sample``."""

    def limited(self, torque: float, velocity: float, position: float) -> float:
        """The torque the drive applies for ``torque`` at ``velocity`` rad/s and ``position``
        rad (where it :attr:`limits`); sets :attr:`overspeed` where it disarms instead."""
        return torque

    def watch(self) -> FaultCode | None:
        """Between frames, in real time: the fault the drive's own watch of the bus raises
        now (a consumed heartbeat or the SYNC fallen silent), if any."""
        return None

    def remote(self, arbitration_id: int, counts: int, velocity: float) -> list[Frame]:
        """The answer to a remote frame on ``arbitration_id`` (none: the drive ignores them)."""
        return []

    def outbox(self) -> list[Frame]:
        """Frames the drive sends in answer to the frame it just took (SDO, heartbeat)."""
        return []

    def new_session(self) -> None:
        """The drive was enabled or its fault cleared: a new controller may count anew."""
        return None  # protocols without counters keep nothing per session
