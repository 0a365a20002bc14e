"""Typed records to and from CAN frames, through the DBC file only.

The DBC holds every layout; this module only knows which message and signal plays which
role (:class:`Roles`) and checks, at load time, that the DBC has them.  The per-tick
frames (command, feedback) go through layouts compiled from the DBC at load time and
checked against cantools (:mod:`drive.protocol.layout`); every other frame through
cantools.  The E2E CRC of every protected frame is :func:`drive.protocol.e2e.profile2_crc`.
``Codec(fast=False)`` is the old path, cantools for everything (``cantools.autosar``'s
CRC included), kept to measure against.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from cantools.autosar.end_to_end import compute_profile2_crc

from drive.core.timeline import NO_COMMAND
from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc, load_can_database
from drive.protocol.e2e import profile2_crc
from drive.protocol.layout import Layout, NotCompilable

DEFAULT_DBC = builtin_dbc("drive.dbc")


def _fast_crc(payload: bytes, data_id: int) -> int:
    return profile2_crc(payload, bytes((data_id,)))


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


@dataclass(frozen=True, slots=True)
class TorqueCommand:
    torque: float
    counter: int
    sample: int  # the feedback's SampleIndex it answers


@dataclass(frozen=True, slots=True)
class EncoderFeedback:
    counts: int  # the position signal as an integer (its value when the unit is counts)
    counter: int
    sample: int  # SampleIndex, modulo 2**16
    applied_age: int  # of the command applied over the sample that ended now; NO_COMMAND
    position: float = 0.0  # the position signal's value, in its unit


@dataclass(frozen=True, slots=True)
class DriveStatus:
    state: str
    fault: str
    applied_torque: float
    sample: int = 0  # StatusSample, modulo 2**16
    counter: int = 0


@dataclass(frozen=True, slots=True)
class DriveControl:
    command: str
    counter: int = 0


@dataclass(frozen=True, slots=True)
class Telemetry:
    speed: float
    tracking_error: float
    theta1: float
    theta2: float
    excitation: float
    tick: int


@dataclass(frozen=True, slots=True)
class Truth:
    speed: float
    bristle: float


Record = TorqueCommand | EncoderFeedback | DriveStatus | DriveControl | Telemetry | Truth


class Codec:
    """Frames of one DBC, by role."""

    def __init__(self, dbc: str | Path = DEFAULT_DBC, roles: Roles | None = None, fast: bool = True) -> None:
        self.path = Path(dbc)
        self.roles = roles or Roles()
        self.db = load_can_database(self.path)
        r = self.roles
        self._cmd = self._message(
            "command", r.command, [r.command_torque, r.command_counter, r.command_crc, r.command_sample]
        )
        self._fb = self._message(
            "feedback",
            r.feedback,
            [
                r.feedback_position,
                r.feedback_counter,
                r.feedback_crc,
                r.feedback_sample,
                r.feedback_applied_age,
            ],
        )
        self._status = self._message(
            "status",
            r.status,
            [
                r.status_state,
                r.status_fault,
                r.status_applied_torque,
                r.status_sample,
                r.status_counter,
                r.status_crc,
            ],
        )
        self._control = self._message(
            "control", r.control, [r.control_command, r.control_counter, r.control_crc]
        )
        self._tel = [
            self._message("telemetry_state", r.telemetry_state, [r.telemetry_speed, r.telemetry_error]),
            self._message(
                "telemetry_estimates", r.telemetry_estimates, [r.telemetry_theta1, r.telemetry_theta2]
            ),
            self._message(
                "telemetry_excitation", r.telemetry_excitation, [r.telemetry_level, r.telemetry_tick]
            ),
        ]
        self._truth = self._message("truth", r.truth, [r.truth_speed, r.truth_bristle])
        torque = self._cmd.get_signal_by_name(r.command_torque)
        self.torque_resolution = float(torque.scale)
        self.torque_range = (float(torque.minimum), float(torque.maximum))
        self.command_id = self._cmd.frame_id
        self.feedback_id = self._fb.frame_id
        self.status_id = self._status.frame_id
        self.control_id = self._control.frame_id
        self.telemetry_ids = tuple(m.frame_id for m in self._tel)
        self.truth_id = self._truth.frame_id
        self._cmd_data_id = self._data_id(self._cmd)
        self._fb_data_id = self._data_id(self._fb)
        self._status_data_id = self._data_id(self._status)
        self._control_data_id = self._data_id(self._control)
        self._by_id = {m.frame_id: m for m in self.db.messages}
        # one CRC for every protected frame: crcmod-plus's, or cantools' on the old path
        self._crc = _fast_crc if fast else compute_profile2_crc
        self._cmd_id_byte = bytes((self._cmd_data_id,))
        self._fb_id_byte = bytes((self._fb_data_id,))
        self._cmd_layout = self._compile(
            fast, self._cmd, r.command_crc, (r.command_torque, r.command_counter, r.command_sample)
        )
        self._fb_layout = self._compile(
            fast,
            self._fb,
            r.feedback_crc,
            (r.feedback_position, r.feedback_counter, r.feedback_sample, r.feedback_applied_age),
        )
        self._states = self._choices(self._status, r.status_state)
        self._faults = self._choices(self._status, r.status_fault)
        self._commands = self._choices(self._control, r.control_command)

    # --- loading -----------------------------------------------------------------------

    def _message(self, role: str, name: str, signals: list[str]) -> Any:
        try:
            msg = self.db.get_message_by_name(name)
        except KeyError:
            raise ConfigError(f"{self.path}: no message {name!r} (role {role})") from None
        have = {s.name for s in msg.signals}
        for sig in signals:
            if sig not in have:
                raise ConfigError(
                    f"{self.path}: message {name!r} has no signal {sig!r} (role {role}); "
                    f"it has {', '.join(sorted(have))}"
                )
        return msg

    def _compile(self, fast: bool, msg: Any, crc: str, signals: tuple[str, ...]) -> Layout | None:
        """A compiled layout of ``msg``'s ``signals``, where its CRC is byte 0 as profile 2
        puts it; ``None`` keeps cantools for the message."""
        sig = msg.get_signal_by_name(crc)
        if not fast or sig.start != 0 or sig.length != 8 or msg.length < 2:
            return None
        try:
            return Layout(msg, signals)
        except NotCompilable:
            return None

    def _data_id(self, msg: Any) -> int:
        attr = msg.dbc.attributes.get("E2EDataID") if msg.dbc is not None else None
        if attr is None:
            raise ConfigError(f"{self.path}: message {msg.name!r} has no E2EDataID attribute")
        return int(attr.value)

    def _choices(self, msg: Any, signal: str) -> dict[str, int]:
        choices = msg.get_signal_by_name(signal).choices
        if not choices:
            raise ConfigError(f"{self.path}: signal {signal!r} of {msg.name!r} has no value table (VAL_)")
        return {str(name): int(value) for value, name in choices.items()}

    def check_torque_limit(self, limit: float) -> None:
        """Refuse a torque limit that the command signal cannot carry."""
        low, high = self.torque_range
        if not (low <= -limit and limit <= high):
            raise ConfigError(
                f"{self.path}: signal {self.roles.command_torque!r} spans [{low:g}, {high:g}] N m, "
                f"which cannot hold the torque limit {limit:g} N m"
            )

    # --- encoding ----------------------------------------------------------------------

    def _protect(self, payload: bytes, data_id: int) -> bytes:
        crc = self._crc(payload, data_id)
        assert crc is not None  # None only for payloads shorter than 2 bytes
        return bytes((crc,)) + payload[1:]

    def encode_command(self, torque: float, counter: int, sample: int) -> bytes:
        layout = self._cmd_layout
        if layout is not None:
            raw = layout.pack((torque, counter & 0xF, sample & 0xFFFF))
            crc = profile2_crc(raw.to_bytes(layout.length, "little"), self._cmd_id_byte)
            return (raw | crc).to_bytes(layout.length, "little")
        r = self.roles
        raw = self._cmd.encode(
            {
                r.command_torque: torque,
                r.command_counter: counter & 0xF,
                r.command_crc: 0,
                r.command_sample: sample & 0xFFFF,
            },
            strict=False,
        )
        return self._protect(raw, self._cmd_data_id)

    def encode_feedback(self, counts: float, counter: int, sample: int, applied_age: int) -> bytes:
        """``counts``: the position signal's value in its unit (an integer for counts)."""
        layout = self._fb_layout
        if layout is not None:
            raw = layout.pack((counts, counter & 0xF, sample & 0xFFFF, min(applied_age, NO_COMMAND)))
            crc = profile2_crc(raw.to_bytes(layout.length, "little"), self._fb_id_byte)
            return (raw | crc).to_bytes(layout.length, "little")
        r = self.roles
        raw = self._fb.encode(
            {
                r.feedback_position: counts,
                r.feedback_counter: counter & 0xF,
                r.feedback_crc: 0,
                r.feedback_sample: sample & 0xFFFF,
                r.feedback_applied_age: min(applied_age, NO_COMMAND),
            },
            strict=False,
        )
        return self._protect(raw, self._fb_data_id)

    def encode_status(
        self, state: str, fault: str, applied_torque: float, counter: int = 0, sample: int = 0
    ) -> bytes:
        r = self.roles
        raw = self._status.encode(
            {
                r.status_state: self._states[state],
                r.status_fault: self._faults[fault],
                r.status_applied_torque: applied_torque,
                r.status_sample: sample & 0xFFFF,
                r.status_counter: counter & 0xF,
                r.status_crc: 0,
            }
        )
        return self._protect(raw, self._status_data_id)

    def encode_control(self, command: str, counter: int = 0) -> bytes:
        try:
            value = self._commands[command]
        except KeyError:
            raise ConfigError(
                f"unknown drive command {command!r}; expected one of {list(self._commands)}"
            ) from None
        r = self.roles
        raw = self._control.encode(
            {r.control_command: value, r.control_counter: counter & 0xF, r.control_crc: 0}
        )
        return self._protect(raw, self._control_data_id)

    def encode_telemetry(self, t: Telemetry) -> list[tuple[int, bytes]]:
        r = self.roles
        values = (
            {r.telemetry_speed: t.speed, r.telemetry_error: t.tracking_error},
            {r.telemetry_theta1: t.theta1, r.telemetry_theta2: t.theta2},
            {r.telemetry_level: t.excitation, r.telemetry_tick: t.tick & 0xFFFFFFFF},
        )
        return [
            (m.frame_id, bytes(m.encode(v, strict=False))) for m, v in zip(self._tel, values, strict=True)
        ]

    def encode_truth(self, speed: float, bristle: float) -> bytes:
        r = self.roles
        return bytes(self._truth.encode({r.truth_speed: speed, r.truth_bristle: bristle}, strict=False))

    # --- decoding ----------------------------------------------------------------------

    def _checked(self, msg: Any, data: bytes | bytearray, data_id: int | None) -> dict[str, Any]:
        if len(data) != msg.length:
            raise FrameError(f"{msg.name} (0x{msg.frame_id:03X}): length {len(data)}, expected {msg.length}")
        if data_id is not None and self._crc(bytes(data), data_id) != data[0]:
            raise FrameError(f"{msg.name} (0x{msg.frame_id:03X}): CRC mismatch")
        try:
            values: dict[str, Any] = msg.decode(bytes(data), decode_choices=False)
        except Exception as exc:
            raise FrameError(f"{msg.name} (0x{msg.frame_id:03X}): cannot decode: {exc}") from None
        return values

    def feedback_fields(self, data: bytes) -> tuple[float, int, int, int]:
        """The tick's own decode: (position in its unit, counter, sample, applied age),
        checked (length, CRC), with no record built."""
        layout = self._fb_layout
        if layout is None:
            fb = self.decode_feedback(data)
            return fb.position, fb.counter, fb.sample, fb.applied_age
        position, counter, sample, age = layout.decode(data)  # checks the length
        if profile2_crc(data, self._fb_id_byte) != data[0]:
            raise FrameError(f"{layout.name} (0x{layout.frame_id:03X}): CRC mismatch")
        return float(position), counter, sample, age

    def decode_feedback(self, data: bytes | bytearray) -> EncoderFeedback:
        if self._fb_layout is not None:
            position, counter, sample, age = self.feedback_fields(bytes(data))
            return EncoderFeedback(int(position), counter, sample, age, position)
        r = self.roles
        v = self._checked(self._fb, data, self._fb_data_id)
        value = v[r.feedback_position]
        return EncoderFeedback(
            int(value),
            int(v[r.feedback_counter]),
            int(v[r.feedback_sample]),
            int(v[r.feedback_applied_age]),
            float(value),
        )

    def decode_command(self, data: bytes | bytearray) -> TorqueCommand:
        layout = self._cmd_layout
        if layout is not None:
            torque, counter, sample = layout.decode(data)
            if profile2_crc(data, self._cmd_id_byte) != data[0]:
                raise FrameError(f"{layout.name} (0x{layout.frame_id:03X}): CRC mismatch")
            return TorqueCommand(torque, counter, sample)
        r = self.roles
        v = self._checked(self._cmd, data, self._cmd_data_id)
        return TorqueCommand(float(v[r.command_torque]), int(v[r.command_counter]), int(v[r.command_sample]))

    def decode_status(self, data: bytes | bytearray) -> DriveStatus:
        r = self.roles
        v = self._checked(self._status, data, self._status_data_id)
        return DriveStatus(
            self._name(self._states, v[r.status_state], r.status_state),
            self._name(self._faults, v[r.status_fault], r.status_fault),
            float(v[r.status_applied_torque]),
            int(v[r.status_sample]),
            int(v[r.status_counter]),
        )

    def decode_control(self, data: bytes | bytearray) -> DriveControl:
        r = self.roles
        v = self._checked(self._control, data, self._control_data_id)
        return DriveControl(
            self._name(self._commands, v[r.control_command], r.control_command), int(v[r.control_counter])
        )

    def decode(self, arbitration_id: int, data: bytes | bytearray) -> Record | None:
        """Decode any frame of the protocol; ``None`` for an id the DBC does not define.

        Raises:
            FrameError: wrong length, bad CRC, or a value outside the signal's table.
        """
        if arbitration_id == self.feedback_id:
            return self.decode_feedback(data)
        if arbitration_id == self.command_id:
            return self.decode_command(data)
        if arbitration_id == self.status_id:
            return self.decode_status(data)
        if arbitration_id == self.control_id:
            return self.decode_control(data)
        if arbitration_id == self.truth_id:
            r = self.roles
            v = self._checked(self._truth, data, None)
            return Truth(float(v[r.truth_speed]), float(v[r.truth_bristle]))
        return None  # telemetry comes in three frames (see decode_values), or not ours

    def decode_telemetry(
        self, arbitration_id: int, data: bytes | bytearray, pending: dict[str, float]
    ) -> Telemetry | None:
        """One of the telemetry's three frames (the inverse of :meth:`encode_telemetry`):
        ``pending``, the caller's, holds the tick's first two; the whole record comes with
        the third, and a third without the two before it is dropped."""
        r = self.roles
        first, second, _ = self.telemetry_ids
        v = self._checked(self._by_id[arbitration_id], data, None)
        if arbitration_id == first:
            pending.clear()
            pending.update(speed=v[r.telemetry_speed], error=v[r.telemetry_error])
        elif arbitration_id == second:
            pending.update(theta1=v[r.telemetry_theta1], theta2=v[r.telemetry_theta2])
        elif len(pending) == 4:
            p = {k: float(x) for k, x in pending.items()}
            pending.clear()
            return Telemetry(
                p["speed"],
                p["error"],
                p["theta1"],
                p["theta2"],
                float(v[r.telemetry_level]),
                int(v[r.telemetry_tick]),
            )
        else:
            pending.clear()
        return None

    def decode_values(self, arbitration_id: int, data: bytes | bytearray) -> dict[str, Any] | None:
        """Signal values of any DBC message by name (for logs and tools)."""
        msg = self._by_id.get(arbitration_id)
        if msg is None:
            return None
        return self._checked(msg, data, None)

    def _name(self, table: dict[str, int], value: int, signal: str) -> str:
        for name, v in table.items():
            if v == value:
                return name
        raise FrameError(f"signal {signal!r}: value {value} is not in its value table")

    def message_name(self, arbitration_id: int) -> str | None:
        msg = self._by_id.get(arbitration_id)
        return None if msg is None else str(msg.name)
