"""Drive profiles: what the controller's loop needs from a drive's protocol, by role.

A profile turns received frames into events (a position, a drive state) and produces the
frames of each step of the sequence: start-up, a torque command per tick, shutdown.  The
loop knows these roles only; message names, units, counters and CRCs stay inside the
profile and its DBC.  :class:`BuiltinProfile` is ``dbc/drive.dbc``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import can

from drive.core.controller import round_to_step
from drive.core.encoder import TWO_PI, quantum
from drive.errors import ConfigError, FrameError
from drive.protocol.codec import Codec, DriveStatus
from drive.protocol.e2e import CounterCheck

Frame = tuple[int, bytes]


@dataclass(frozen=True, slots=True)
class State:
    """The drive's state: ``Enabled``, ``Disabled`` or ``Fault``; the torque it applies if known."""

    state: str
    fault: str = "None"
    applied_torque: float | None = None


@dataclass(frozen=True, slots=True)
class Position:
    """A fresh, valid position sample, in rad, and the state where the same frame tells it."""

    value: float
    state: State | None = None


Event = Position | State


class DriveProfile(ABC):
    """One drive on the bus, seen from the controller."""

    name: str = ""

    @abstractmethod
    def startup(self) -> list[Frame]:
        """Frames that bring the drive to torque control (then wait for ``State("Enabled")``)."""

    @abstractmethod
    def command(self, torque: float) -> list[Frame]:
        """The frames of one tick's torque command (N m, already quantised)."""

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

    def outbox(self) -> list[Frame]:
        """Frames the profile wants sent in answer to what it last handled (a state machine)."""
        return []

    @abstractmethod
    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        """(DLC, frames per tick) of the steady traffic, both directions, for the bus load."""

    def message_name(self, arbitration_id: int) -> str:
        return f"0x{arbitration_id:03X}"


class BuiltinProfile(DriveProfile):
    """``dbc/drive.dbc``: E2E-protected command and feedback, status and control frames."""

    name = "builtin"

    def __init__(self, codec: Codec, encoder_bits: int) -> None:
        self.codec = codec
        # rad per unit of the position signal, by its declared unit
        unit = codec.roles.position_unit
        self.q = {"counts": quantum(encoder_bits), "revolutions": TWO_PI, "radians": 1.0}[unit]
        self.counter = 0
        self.feedback_check = CounterCheck()
        self.resolution = codec.torque_resolution

    @property
    def lost(self) -> int:
        return self.feedback_check.lost

    def startup(self) -> list[Frame]:
        return [(self.codec.control_id, self.codec.encode_control("Enable"))]

    def command(self, torque: float) -> list[Frame]:
        data = self.codec.encode_command(torque, self.counter)
        self.counter = (self.counter + 1) & 0xF
        return [(self.codec.command_id, data)]

    def shutdown(self) -> list[Frame]:
        return [*self.command(0.0), (self.codec.control_id, self.codec.encode_control("Disable"))]

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        c = self.codec
        status = c.db.get_message_by_frame_id(c.status_id)
        status_rate = 1.0 / status.cycle_time if status.cycle_time else 0.0
        frames = [(8, 1.0), (8, 1.0), (status.length, status_rate)]
        if telemetry_every:
            frames += [(8, 1.0 / telemetry_every)] * len(c.telemetry_ids)
        return frames

    def handle(self, msg: can.Message) -> Event | None:
        codec = self.codec
        arb = msg.arbitration_id
        if arb == codec.feedback_id:
            fb = codec.decode_feedback(msg.data)
            why = self.feedback_check.check(fb.counter)
            if why is not None:
                raise FrameError(f"{codec.roles.feedback}: {why} counter {fb.counter}")
            return Position(fb.position * self.q)
        if arb == codec.status_id:
            status = codec.decode(arb, msg.data)
            if isinstance(status, DriveStatus):
                return State(status.state, status.fault, status.applied_torque)
        return None

    def quantize(self, torque: float) -> float:
        return round_to_step(torque, self.resolution)

    def check_torque_limit(self, limit: float) -> None:
        self.codec.check_torque_limit(limit)

    def message_name(self, arbitration_id: int) -> str:
        return self.codec.message_name(arbitration_id) or super().message_name(arbitration_id)


def make_profile(
    name: str, codec: Codec, encoder_bits: int, node_id: int = 0, rated_torque: float = 1.0
) -> DriveProfile:
    """The profile ``name`` (``builtin``, ``odrive`` or ``cia402``); ``codec`` is the built-in DBC's."""
    if name == "builtin":
        return BuiltinProfile(codec, encoder_bits)
    if name == "odrive":
        from drive.protocol.odrive import ODriveProfile

        return ODriveProfile(node_id)
    if name == "cia402":
        from drive.protocol.cia402 import CiA402Profile

        return CiA402Profile(node_id, rated_torque, encoder_bits)
    raise ConfigError(f"unknown drive profile {name!r}; expected builtin, odrive or cia402")


def check_node_ids(profile: str, node_ids: list[int], what: str = "axes") -> None:
    """Several axes on one bus need distinct node ids, and a profile that has them."""
    if not node_ids or len(set(node_ids)) != len(node_ids):
        raise ValueError(f"axes: expected distinct node ids, got {node_ids}")
    if profile == "builtin" and len(node_ids) > 1:
        raise ValueError(
            f"axes: the builtin profile has fixed ids; several {what} need profile odrive or cia402"
        )
