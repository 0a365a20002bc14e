"""The built-in drive's frames as typed records, through the DBC file only.

The DBC holds every layout; this module only knows which message and signal plays which
role (:class:`Roles`, the defaults are ``dbc/drive.dbc``'s) and the record of each role.
:class:`Codec` makes one :class:`~drive.protocol.message.MessageCodec` per role from
the DBC at load time (checking that the DBC has its message and signals): its layout,
its value tables and its E2E protection; every role then encodes and decodes alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Literal, NamedTuple

from drive.errors import ConfigError
from drive.protocol.dbcfile import builtin_dbc, load_can_database
from drive.protocol.message import MessageCodec, R
from drive.protocol.states import ControlCommand, DriveState, FaultCode

DEFAULT_DBC = builtin_dbc("drive.dbc")


@dataclass(frozen=True)
class Roles:
    """Which DBC message and signal plays each role; the defaults are ``dbc/drive.dbc``."""

    command: str = "TorqueCommand"
    command_torque: str = "Torque"
    command_counter: str = "TorqueCommand_Counter"
    command_crc: str = "TorqueCommand_CRC"
    command_sample: str = "AnsweredSample"
    feedback: str = "EncoderFeedback"
    feedback_position: str = "Position"
    position_unit: Literal["counts", "revolutions", "radians"] = "counts"  # of feedback_position
    feedback_counter: str = "EncoderFeedback_Counter"
    feedback_crc: str = "EncoderFeedback_CRC"
    feedback_sample: str = "SampleIndex"
    feedback_applied_age: str = "AppliedAge"
    status: str = "DriveStatus"
    status_state: str = "DriveState"
    status_fault: str = "FaultCode"
    status_applied_torque: str = "AppliedTorque"
    status_sample: str = "StatusSample"
    status_counter: str = "DriveStatus_Counter"
    status_crc: str = "DriveStatus_CRC"
    control: str = "DriveControl"
    control_command: str = "ControlCommand"
    control_counter: str = "DriveControl_Counter"
    control_crc: str = "DriveControl_CRC"
    telemetry_state: str = "TelemetryState"
    telemetry_speed: str = "SpeedEstimate"
    telemetry_error: str = "TrackingError"
    telemetry_estimates: str = "TelemetryEstimates"
    telemetry_theta1: str = "Theta1Hat"
    telemetry_theta2: str = "Theta2Hat"
    telemetry_excitation: str = "TelemetryExcitation"
    telemetry_level: str = "ExcitationLevel"
    telemetry_tick: str = "TelemetryTick"
    truth: str = "EmulatorTruth"
    truth_speed: str = "TrueSpeed"
    truth_bristle: str = "BristleState"


class TorqueCommand(NamedTuple):
    torque: float
    counter: int
    sample: int  # the feedback's SampleIndex it answers


class EncoderFeedback(NamedTuple):
    position: Any  # the position signal's value in its unit: an int for counts
    counter: int
    sample: int  # SampleIndex, modulo 2**16
    applied_age: int  # of the command applied over the sample that ended now; NO_COMMAND


class DriveStatus(NamedTuple):
    state: DriveState
    fault: FaultCode
    applied_torque: float
    sample: int  # StatusSample, modulo 2**16
    counter: int


class DriveControl(NamedTuple):
    command: ControlCommand
    counter: int


class TelemetryState(NamedTuple):
    speed: float
    tracking_error: float


class TelemetryEstimates(NamedTuple):
    theta1: float
    theta2: float


class TelemetryExcitation(NamedTuple):
    excitation: float
    tick: int


class Telemetry(NamedTuple):
    """One tick's telemetry, sent in three frames (state, estimates, excitation)."""

    speed: float
    tracking_error: float
    theta1: float
    theta2: float
    excitation: float
    tick: int


class Truth(NamedTuple):
    speed: float
    bristle: float


Record = (
    TorqueCommand
    | EncoderFeedback
    | DriveStatus
    | DriveControl
    | TelemetryState
    | TelemetryEstimates
    | TelemetryExcitation
    | Truth
)


class TelemetryCodec:
    """The telemetry role: one record in three frames, in that order."""

    def __init__(
        self,
        state: MessageCodec[TelemetryState],
        estimates: MessageCodec[TelemetryEstimates],
        excitation: MessageCodec[TelemetryExcitation],
    ) -> None:
        self.parts = (state, estimates, excitation)
        self.ids = tuple(p.frame_id for p in self.parts)

    def encode(self, t: Telemetry) -> list[tuple[int, bytes]]:
        state, estimates, excitation = self.parts
        return [
            (state.frame_id, state.encode((t.speed, t.tracking_error))),
            (estimates.frame_id, estimates.encode((t.theta1, t.theta2))),
            (excitation.frame_id, excitation.encode((t.excitation, t.tick))),
        ]

    def assembler(self) -> TelemetryAssembler:
        return TelemetryAssembler(self)


class TelemetryAssembler:
    """Telemetry frames in, whole records out: a record comes with its third frame, and a
    frame out of the order state, estimates, excitation drops what was pending."""

    def __init__(self, codec: TelemetryCodec) -> None:
        self.codec = codec
        self.pending: list[Any] = []

    def feed(self, arbitration_id: int, data: bytes | bytearray) -> Telemetry | None:
        """Raises FrameError on a frame of the wrong length."""
        index = self.codec.ids.index(arbitration_id)
        values = self.codec.parts[index].fields(data)
        if index != len(self.pending):
            self.pending = [values] if index == 0 else []
            return None
        self.pending.append(values)
        if index < 2:
            return None
        (speed, error), (theta1, theta2), (level, tick) = self.pending
        self.pending = []
        return Telemetry(speed, error, theta1, theta2, level, tick)


class Codec:
    """The roles of one DBC, each a :class:`MessageCodec` (``command``, ``feedback``,
    ``status``, ``control``, ``truth``) or three (``telemetry``)."""

    message_codec = MessageCodec  # what each role is made as (a benchmark swaps it)

    def __init__(self, dbc: str | Path = DEFAULT_DBC, roles: Roles | None = None) -> None:
        self.path = Path(dbc)
        self.roles = r = roles or Roles()
        self.db = load_can_database(self.path)
        self.command = self._role(
            "command",
            r.command,
            TorqueCommand,
            (r.command_torque, r.command_counter, r.command_sample),
            crc=r.command_crc,
        )
        self.feedback = self._role(
            "feedback",
            r.feedback,
            EncoderFeedback,
            (r.feedback_position, r.feedback_counter, r.feedback_sample, r.feedback_applied_age),
            crc=r.feedback_crc,
        )
        self.status = self._role(
            "status",
            r.status,
            DriveStatus,
            (r.status_state, r.status_fault, r.status_applied_torque, r.status_sample, r.status_counter),
            crc=r.status_crc,
            named={"state": DriveState, "fault": FaultCode},
        )
        self.control = self._role(
            "control",
            r.control,
            DriveControl,
            (r.control_command, r.control_counter),
            crc=r.control_crc,
            named={"command": ControlCommand},
        )
        self.telemetry = TelemetryCodec(
            self._role(
                "telemetry_state", r.telemetry_state, TelemetryState, (r.telemetry_speed, r.telemetry_error)
            ),
            self._role(
                "telemetry_estimates",
                r.telemetry_estimates,
                TelemetryEstimates,
                (r.telemetry_theta1, r.telemetry_theta2),
            ),
            self._role(
                "telemetry_excitation",
                r.telemetry_excitation,
                TelemetryExcitation,
                (r.telemetry_level, r.telemetry_tick),
            ),
        )
        self.truth = self._role("truth", r.truth, Truth, (r.truth_speed, r.truth_bristle))
        roles_by_id = (
            self.command,
            self.feedback,
            self.status,
            self.control,
            *self.telemetry.parts,
            self.truth,
        )
        self._by_id: dict[int, MessageCodec[Any]] = {m.frame_id: m for m in roles_by_id}
        self._names = {m.frame_id: str(m.name) for m in self.db.messages}
        torque = self.command.message.get_signal_by_name(r.command_torque)
        self.torque_resolution = float(torque.scale)
        self.torque_range = (float(torque.minimum), float(torque.maximum))

    def _role(
        self,
        role: str,
        name: str,
        record: type[R],
        signals: tuple[str, ...],
        crc: str | None = None,
        named: Mapping[str, type[Enum]] | None = None,
    ) -> MessageCodec[R]:
        try:
            msg = self.db.get_message_by_name(name)
        except KeyError:
            raise ConfigError(f"{self.path}: no message {name!r} (role {role})") from None
        return self.message_codec(msg, record, signals, crc=crc, named=named, where=self.path, role=role)

    def check_torque_limit(self, limit: float) -> None:
        """Refuse a torque limit that the command signal cannot carry."""
        low, high = self.torque_range
        if not (low <= -limit and limit <= high):
            raise ConfigError(
                f"{self.path}: signal {self.roles.command_torque!r} spans [{low:g}, {high:g}] N m, "
                f"which cannot hold the torque limit {limit:g} N m"
            )

    def decode(self, arbitration_id: int, data: bytes | bytearray) -> Record | None:
        """The record of any role's frame; ``None`` for an id no role has.

        Raises:
            FrameError: wrong length, bad CRC, or a value outside the signal's table.
        """
        role = self._by_id.get(arbitration_id)
        return None if role is None else role.decode(data)

    def message_name(self, arbitration_id: int) -> str | None:
        """The DBC's name of any of its messages."""
        return self._names.get(arbitration_id)
