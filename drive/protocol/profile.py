"""Drive profiles: what the controller's loop needs from a drive's protocol, by role.

A profile turns received frames into events (a position, a drive state) and produces the
frames of each step of the sequence: start-up, a torque command per tick, shutdown.  The
loop knows these roles only; message names, units, counters and CRCs stay inside the
profile and its DBC.  The profiles themselves are :mod:`drive.protocol.profiles`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import NamedTuple

import can

from drive.base.canid import EXTENDED, FD, ID_MASK
from drive.protocol.busload import BusFrame
from drive.protocol.states import DriveState, FaultCode

new_record = tuple.__new__  # a NamedTuple from a tuple in its field order, checked by no one


Frame = tuple[int, bytes]  # (id, data); the id a key of drive.base.canid: EXTENDED, FD over its bits


def frame_key(msg: can.Message) -> int:
    """A received frame's id as the profiles' ids are keyed (EXTENDED set on a 29-bit id)."""
    return msg.arbitration_id | EXTENDED if msg.is_extended_id else msg.arbitration_id


def message(key: int, data: bytes, timestamp: float = 0.0, is_rx: bool = True) -> can.Message:
    """A frame to send, from a :data:`Frame`'s id key and data (``is_rx`` as the log keeps it:
    python-can's default, False for the controller's own)."""
    fd = bool(key & FD)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=key & ID_MASK,
        data=data,
        is_extended_id=bool(key & EXTENDED),
        is_fd=fd,
        bitrate_switch=fd,
        is_rx=is_rx,
    )


class State(NamedTuple):
    """The drive's state: ``Enabled``, ``Disabled`` or ``Fault``, with the fault's text.

    ``applied_torque``, where the drive reports it, is the torque it applied over the sample
    that ended at drive sample ``sample`` (``None``: the protocol does not say which);
    ``commanded``, where the profile knows it, the command the drive held over that sample;
    ``settling_from`` the one it held before: a report between the two is a measurement
    still settling (a current loop and its filter lag a step, and a frame that came soon
    after the one before leaves them little time).
    """

    state: DriveState
    fault: str = FaultCode.NONE  # a FaultCode where the drive has one, else the protocol's words
    applied_torque: float | None = None
    sample: int | None = None
    detail: str = ""  # what the protocol calls the state, where it says more (ODrive: the axis state)
    commanded: float | None = None
    settling_from: float | None = None


class Position(NamedTuple):
    """A fresh, valid position, in rad, and the state where the same frame tells it.

    ``sample`` is the drive's sample count at which it was measured, where the protocol
    carries one (else the loop places it); ``applied_age`` the drive's report of the command
    it applied over the sample that ended then (see :mod:`drive.core.timeline`).
    """

    value: float
    state: State | None = None
    sample: int | None = None
    applied_age: int | None = None


Event = Position | State


class DriveProfile(ABC):
    """One drive on the bus, seen from the controller."""

    name: str = ""
    # where a drive whose encoder counts against its torque is put right (drive commission)
    direction_fix: str = "the drive's encoder or motor direction"
    #: samples over which the drive applies a command after the one it answers; ``None``:
    #: it holds the last command until its watchdog (the inference of lost reports uses it)
    hold: int | None = None
    #: the step of the torque the drive reports applying (0: float32)
    quantum: float = 0.0
    #: samples a command waits in the drive beyond the sample it answers before it acts (a
    #: CiA 402 drive takes it at the next SYNC): the tracking bandwidth allows less for it
    command_delay: int = 0
    #: how far the drive's report of the torque it applied may stray from it, N m: the
    #: drive measures it (0: the report is the torque it applied)
    measured_band: float = 0.0
    #: of how many of the last commands a report of the applied torque with no sample may
    #: be (0: any in flight); a measured one is paired with the nearest, so fewer is sharper
    reports_among: int = 0
    #: whether the drive may apply less torque than commanded, of the same sign, by its own
    #: limits (saturation, counted); else any shortfall beyond :attr:`measured_band` stops
    clamps: bool = True
    #: s the start-up waits between :meth:`startup` and :meth:`startup_after` (a motor
    #: that writes its zero to flash is silent meanwhile)
    startup_wait_s: float = 0.0
    #: what that wait is for, said when it begins
    startup_wait_for: str = ""
    #: whether the profile answers frames itself (its :meth:`outbox`)
    answers: bool = False
    #: whether :meth:`clear_fault` retries and times out by itself (then a Fault reported
    #: after it is final, not a state the drive sent before it took the request)
    resets_itself: bool = False
    #: what the start-up waits for, said when it times out ("" where the state says it)
    waiting_for: str = ""
    #: positions placed by their arrival on the drive's own clock (no sample count in the
    #: frame): the loop times them before the run, against the rate it wants
    placed_by_arrival: bool = False
    #: whether the drive sends only when asked (MIT mode): a tick with no fresh position
    #: still sends it a frame (:meth:`poll`)
    polls: bool = False
    #: replies told late by their time, each placed at its own frame (a drive that polls)
    late: int = 0
    #: whether the protocol's own ids are 29-bit (moteus): then an extended frame is not
    #: someone else's by that alone
    extended: bool = False
    #: whether its frames are CAN FD: the bus must carry them
    fd: bool = False

    def commanded(self, msg: can.Message) -> float | None:
        """The torque a command frame of this profile carries, as a listener sees it on the
        bus (``drive monitor``); ``None`` for any other frame."""
        return None

    def reported(self) -> dict[str, float]:
        """What the drive said of itself with its last position, beyond it (its own speed
        in rad/s, torque in N m, temperature...): for the log's views, never for the law."""
        return {}

    def poll(self) -> list[Frame]:
        """The frame that asks a drive that :attr:`polls` for its position, where a tick has
        no fresh one to answer."""
        return []

    def stamp(self, t: float) -> None:  # noqa: B027 (most count nothing)
        """The newest frame this profile made went out at ``t`` (s, as the log stamps it):
        the replies of a drive that :attr:`polls` are told apart by their time."""

    def listening(self) -> None:  # noqa: B027 (most count nothing)
        """The profile follows a bus it does not send on (``drive monitor``, a log's
        replay): what it counts of its own frames comes from :meth:`sent`."""

    def sent(self, msg: can.Message) -> None:  # noqa: B027 (most count nothing)
        """A frame on one of :meth:`send_ids`, as a listener sees it on the bus."""

    def stops(self, msg: can.Message) -> bool:
        """Whether a frame of this profile, as a listener sees it on the bus, is its
        shutdown's (the run ends there): the replay of a log ends on it."""
        return False

    def position_rate_advice(self, period_ms: float) -> str:
        """What makes the drive send its position every ``period_ms`` (said when it is slower)."""
        return f"make the drive send its position every {period_ms:g} ms"

    @abstractmethod
    def startup(self) -> list[Frame]:
        """Frames that bring the drive to torque control (then wait for ``State("Enabled")``)."""

    @abstractmethod
    def command(self, torque: float, sample: int) -> list[Frame]:
        """The frames of the torque command (N m, already quantised) answering ``sample``."""

    @abstractmethod
    def shutdown(self) -> list[Frame]:
        """Zero torque, then back to a disabled state."""

    @abstractmethod
    def handle(self, msg: can.Message) -> Event | None:
        """The event a received frame carries, if any.

        Raises:
            FrameError: the frame belongs to the drive but fails a check.
        """

    @abstractmethod
    def quantize(self, torque: float) -> float:
        """The torque as the drive will decode it from a command."""

    @abstractmethod
    def check_torque_limit(self, limit: float) -> None:
        """Raise ConfigError if the command cannot carry ``limit``."""

    @property
    def lost(self) -> int:
        """Feedback frames known to be lost (from counters), where the protocol tells."""
        return 0

    @abstractmethod
    def receive_ids(self) -> list[int]:
        """The ids the controller reads from this drive (kernel filters on SocketCAN)."""

    @abstractmethod
    def send_ids(self) -> list[int]:
        """The ids the controller sends to this drive: a frame on one of them from the bus is
        another sender's (watched, so in the kernel filters too)."""

    def startup_after(self) -> list[Frame]:
        """The start-up's frames after its wait (:attr:`startup_wait_s`)."""
        return []

    def clear_fault(self) -> list[Frame]:
        """Frames that ask the drive to clear a latched fault (none: the start-up does)."""
        return []

    def feeding(self) -> list[Frame]:
        """Frames that keep the drive's watchdog fed while the start-up waits for it to
        report Enabled, sent once a period (none: the start-up's frames do)."""
        return []

    def outbox(self) -> list[Frame]:
        """Frames the profile wants sent in answer to what it last handled (a state machine)."""
        return []

    def cycle_frames(self) -> list[Frame]:
        """Frames the bus needs once per period whatever the axes do (CiA 402: the SYNC):
        after each tick's commands, and between frames while the loop waits to start or stop."""
        return []

    #: where the loop runs on its own clock, the cycle frames open each period and the
    #: commands answer within this share of it (CiA 402: the SYNC, then the RPDOs within
    #: the drive's sync window 0x1007); 0: the commands go out first, the cycle after them
    cycle_window: float = 0.0

    def periodic(self) -> list[tuple[int, Frame]]:
        """Frames the bus needs every so many periods, as (periods, frame), alongside the
        cycle frames (CiA 402: the controller's own heartbeat, which the drive consumes)."""
        return []

    def notes(self) -> list[str]:
        """What the drive said of itself that the run's summary should carry (CiA 402: its
        EMCY, its warning bit), each a sentence."""
        return []

    def cycle_sent(self, arbitration_id: int, t: float) -> None:  # noqa: B027 (most have no cycle)
        """A frame on an id of :meth:`cycle_frames` went out, stamped ``t`` (s, the frame's
        timestamp as the traffic log keeps it): the drive's time, where a SYNC counts it."""

    def listen(self, msg: can.Message) -> Event | None:
        """:meth:`handle` for a listener to the bus (``drive monitor``, the replay of a log),
        which sees the cycle frames the controller sent among the drive's."""
        for arb, _ in self.cycle_frames():
            if msg.arbitration_id == arb:
                self.cycle_sent(arb, float(msg.timestamp))
                return None
        return self.handle(msg)

    @abstractmethod
    def frames_per_tick(self, telemetry_every: int) -> Sequence[tuple[int, float] | BusFrame]:
        """(DLC, frames per tick) of the steady traffic, both directions, for the bus load."""

    def message_name(self, arbitration_id: int) -> str:
        return f"0x{arbitration_id:03X}"
