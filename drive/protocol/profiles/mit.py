"""MIT mode, the Mini Cheetah actuator's protocol, as a drive profile: the one description
both the controller's profile and the emulated motor use.

``dbc/mit.dbc`` holds the frames: a command of five raw codes (position, velocity, kp,
kd, feedforward torque) on the motor's id, and its reply (the motor id, position, velocity
and torque, then what the firmware adds: :mod:`drive.protocol.profiles.mit_presets`) on
the master id, or on the motor's own id where its firmware does so.  Each code is a
linear map over the motor's own range (:class:`MitRanges`).  The special frames (enter
and exit motor mode, set zero, Damiao's clear error) are values of the command frame.

Torque goes through ``t_ff`` with kp = kd = 0.  The protocol has no counter and no
sample: a motor replies once to every frame it takes, so drive time is the count of
frames sent, and a reply is placed at the newest one's sample; a second reply to one
frame is refused.  Each reply's torque is held to the command the motor held over its
sample (:attr:`State.commanded`): a motor that stopped applying it (Katz firmware's CAN
timeout zeroes the command and says nothing) stops the run.  A torque of exactly zero
has no code (4095 steps over [-T_MAX, T_MAX]): the nearest is T_MAX/4095 off, and every
stop ends in exit motor mode.

Set zero is taken outside motor mode only (Katz firmware), and the motor writes it to
flash, silent for about a second: the start-up leaves motor mode, sets the zero, waits
(``zero_wait_s``), then enters.
"""

from __future__ import annotations

from typing import NamedTuple

import can

from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import Event, Frame, State
from drive.protocol.profiles.mit_presets import FAMILIES, PRESETS, MitRanges
from drive.protocol.replies import COMMAND, OTHER, POLL, OneReplyEach
from drive.protocol.replies import ENTER as ENTER_KIND
from drive.protocol.replies import EXIT as EXIT_KIND
from drive.protocol.states import DriveState

__all__ = ["PRESETS", "MitRanges"]

MIT_DBC = builtin_dbc("mit.dbc")
NODE_IDS: tuple[int, int] = (1, 127)  # motor ids; the reply goes to the master id (0 by default)
# t_ff codes of the special frames, every other field at its maximum
ENTER, EXIT, ZERO, CLEAR = 0xFFC, 0xFFD, 0xFFE, 0xFFB
SPECIAL = {ENTER: "enter motor mode", EXIT: "exit motor mode", ZERO: "set zero", CLEAR: "clear error"}
REPLY_LENGTHS = (6, 7, 8)  # Mini Cheetah; Katz with the bus voltage; with temperature and error
VOLTAGE_MAX = 40.0  # V: Katz firmware's bus voltage code spans [0, VB_MAX]
# CubeMars's error codes in the 8-byte reply (AK manual V1.0.18, MIT mode's reply)
ERRORS = {
    1: "motor over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "MOSFET over-temperature",
    7: "motor lock-up",
}
# Damiao's states in the reply's high nibble (damiao-motor 1.0.6, core/motor.py)
DAMIAO_DISABLED, DAMIAO_ENABLED, DAMIAO_LOST_COMM = 0x0, 0x1, 0xD
DAMIAO_STATES = {
    0x8: "over-voltage",
    0x9: "under-voltage",
    0xA: "over-current",
    0xB: "MOSFET over-temperature",
    0xC: "rotor over-temperature",
    0xD: "communication lost (its CAN timeout)",
    0xE: "overload",
}


def error_text(code: int) -> str:
    return f"error code {code} ({ERRORS[code]})" if code in ERRORS else f"error code {code}"


def damiao_text(status: int) -> str:
    return f"state 0x{status:X} ({DAMIAO_STATES.get(status, 'not a state Damiao documents')})"


class MitFirmware(NamedTuple):
    """What the motor's firmware replies: its family's layout, the reply's length, the
    temperature byte's offset, and whether it replies on its own id."""

    family: str = "cubemars"
    reply_length: int = 8
    temperature_offset: int = 40
    reply_on_motor: bool = False


CUBEMARS = MitFirmware()


def to_code(x: float, low: float, high: float, bits: int) -> int:
    """``x`` on the ``bits``-wide code of [low, high], the nearest, clamped (the vendors'
    float_to_uint truncates; the nearest code halves the error)."""
    top = (1 << bits) - 1
    code = round((x - low) * top / (high - low))
    return 0 if code < 0 else top if code > top else code


def from_code(code: int, low: float, high: float, bits: int) -> float:
    """What a ``bits``-wide code of [low, high] stands for (the vendors' uint_to_float)."""
    return code * (high - low) / ((1 << bits) - 1) + low


class MitReply(NamedTuple):
    motor_id: int  # Damiao: its low 4 bits
    position: float  # rad
    velocity: float  # rad/s
    torque: float  # N m
    position_code: int
    temperature: float | None = None  # deg C: CubeMars's, Damiao's MOSFET's
    error: int | None = None  # CubeMars: 0, no fault
    voltage: float | None = None  # V: Katz's 7-byte reply
    status: int | None = None  # Damiao's state
    rotor_temperature: float | None = None  # deg C: Damiao's


class MitDatabase(NodeMessages):
    """The messages of ``dbc/mit.dbc`` on one motor's ids."""

    def __init__(self, motor_id: int, reply_id: int, reply: str) -> None:
        super().__init__(MIT_DBC, ("MIT_Command", reply), "MIT mode")
        self._set_ids({"MIT_Command": motor_id, reply: reply_id})


def reply_message(firmware: MitFirmware) -> str:
    """The DBC message of the firmware's reply."""
    if firmware.family == "damiao":
        return "Damiao_Reply"
    return "MIT_Reply_Voltage" if firmware.reply_length == 7 else "MIT_Reply"


class MitCodec:
    """The frames of one motor at ``motor_id``, replying on ``reply_id`` (its master id)
    or, as ``firmware`` says, on its own, with ``ranges``."""

    def __init__(
        self, motor_id: int, ranges: MitRanges, reply_id: int = 0, firmware: MitFirmware = CUBEMARS
    ) -> None:
        low, high = NODE_IDS
        if not low <= motor_id <= high:
            raise ConfigError(f"MIT motor id: expected a number from {low} to {high}, got {motor_id}")
        if firmware.family not in FAMILIES:
            raise ConfigError(f"MIT firmware {firmware.family!r}: expected one of {', '.join(FAMILIES)}")
        if firmware.reply_length not in REPLY_LENGTHS or (
            firmware.family == "damiao" and firmware.reply_length != 8
        ):
            raise ConfigError(
                f"MIT reply_length {firmware.reply_length}: expected "
                + ("8 for Damiao" if firmware.family == "damiao" else "6, 7 or 8")
            )
        if firmware.reply_on_motor:
            reply_id = motor_id
        elif reply_id == motor_id:
            raise ConfigError(
                f"MIT reply_id {reply_id} is the motor's own id: expected the master id (or reply_on: motor)"
            )
        self.firmware = firmware
        self.reply_name = reply_message(firmware)
        self.db = db = MitDatabase(motor_id, reply_id, self.reply_name)
        self.motor_id = motor_id
        self.reply_id = reply_id
        self.ranges = ranges
        m = db.messages
        self._command = Layout(m["MIT_Command"], ("P_des", "V_des", "Kp", "Kd", "T_ff"))
        self._reply = Layout(m[self.reply_name], [s.name for s in m[self.reply_name].signals])
        self._zero_kp = to_code(0.0, 0.0, ranges.kp_max, 12)
        self._mid = (
            to_code(0.0, -ranges.p_max, ranges.p_max, 16),
            to_code(0.0, -ranges.v_max, ranges.v_max, 12),
        )
        self.t_step = 2 * ranges.t_max / 4095
        self._id_mask = 0xF if firmware.family == "damiao" else 0xFF

    def special(self, code: int) -> bytes:
        """The frame of a special request (``ENTER``, ``EXIT``, ``ZERO``, ``CLEAR``)."""
        return self._command.encode((0xFFFF, 0xFFF, 0xFFF, 0xFFF, code))

    def torque_code(self, torque: float) -> int:
        t = self.ranges.t_max
        return to_code(torque, -t, t, 12)

    def torque(self, torque: float) -> bytes:
        """A torque command: kp = kd = 0, position and velocity at their zero codes."""
        p, v = self._mid
        return self._command.encode((p, v, self._zero_kp, self._zero_kp, self.torque_code(torque)))

    def quantize(self, torque: float) -> float:
        t = self.ranges.t_max
        return from_code(self.torque_code(torque), -t, t, 12)

    def command_fields(self, data: bytes | bytearray) -> tuple[int, ...]:
        """The raw codes of a command frame (P, V, Kp, Kd, T), its length checked."""
        if len(data) != 8:
            raise FrameError(f"MIT_Command (0x{self.motor_id:03X}): length {len(data)}, expected 8")
        return tuple(int(c) for c in self._command.decode(bytes(data)))

    def decode_command(self, codes: tuple[int, ...]) -> tuple[float, float, float, float, float]:
        """A command's values: p_des, v_des, kp, kd, t_ff."""
        r = self.ranges
        p, v, kp, kd, t = codes
        return (
            from_code(p, -r.p_max, r.p_max, 16),
            from_code(v, -r.v_max, r.v_max, 12),
            from_code(kp, 0.0, r.kp_max, 12),
            from_code(kd, 0.0, r.kd_max, 12),
            from_code(t, -r.t_max, r.t_max, 12),
        )

    def owns(self, data: bytes | bytearray) -> bool:
        """Whether a reply on the reply id is this motor's (byte 0: its id, Damiao's low 4 bits)."""
        return bool(data) and (data[0] & self._id_mask) == (self.motor_id & self._id_mask)

    def reply(
        self,
        position: float,
        velocity: float,
        torque: float,
        temperature: float = 30.0,
        error: int = 0,
        voltage: float = 24.0,
        status: int = DAMIAO_ENABLED,
    ) -> bytes:
        """The motor's reply as its firmware builds it (``error``: CubeMars's code;
        ``status``: Damiao's state; each only where the layout has it)."""
        r, fw = self.ranges, self.firmware
        codes = [
            to_code(position, -r.p_max, r.p_max, 16),
            to_code(velocity, -r.v_max, r.v_max, 12),
            to_code(torque, -r.t_max, r.t_max, 12),
        ]
        temp = max(0, min(255, round(temperature + fw.temperature_offset)))
        values: tuple[int, ...]
        if fw.family == "damiao":
            values = (status, self.motor_id & 0xF, *codes, temp, temp)
        elif fw.reply_length == 7:
            values = (self.motor_id, *codes, to_code(voltage, 0.0, VOLTAGE_MAX, 8))
        else:
            values = (self.motor_id, *codes, temp, error)
        return self._reply.encode(values)[: fw.reply_length]

    def decode_reply(self, data: bytes | bytearray) -> MitReply:
        fw = self.firmware
        n = len(data)
        if n != fw.reply_length:
            raise FrameError(
                f"{self.reply_name} (0x{self.reply_id:03X}): length {n}, expected {fw.reply_length} "
                "(mit.reply_length, as the motor's firmware replies)"
            )
        size = self._reply.length  # a 6-byte reply is read as the 8-byte one, cut
        values = self._reply.decode(data if n == size else bytes(data).ljust(size, b"\0"))
        offset = fw.temperature_offset
        if fw.family == "damiao":  # the state before the id, two temperatures, no error
            status, motor, p, v, t, mos, rotor = values
            return self._read(
                motor,
                p,
                v,
                t,
                float(mos) - offset,
                status=int(status),
                rotor_temperature=float(rotor) - offset,
            )
        if n == 7:
            motor, p, v, t, vb = values
            return self._read(motor, p, v, t, voltage=from_code(vb, 0.0, VOLTAGE_MAX, 8))
        motor, p, v, t, temp, err = values
        if n == 8:
            return self._read(motor, p, v, t, float(temp) - offset, int(err))
        return self._read(motor, p, v, t)

    def _read(
        self,
        motor: int,
        p: int,
        v: int,
        t: int,
        temperature: float | None = None,
        error: int | None = None,
        voltage: float | None = None,
        status: int | None = None,
        rotor_temperature: float | None = None,
    ) -> MitReply:
        """A reply's codes, in the motor's units."""
        r = self.ranges
        return MitReply(
            int(motor),
            from_code(p, -r.p_max, r.p_max, 16),
            from_code(v, -r.v_max, r.v_max, 12),
            from_code(t, -r.t_max, r.t_max, 12),
            int(p),
            temperature,
            error,
            voltage,
            status,
            rotor_temperature,
        )


class MitProfile(OneReplyEach):
    """One MIT-mode motor (drive time: :mod:`drive.protocol.replies`).  Start-up: enter
    motor mode, Enabled at its first reply (Damiao: at the first that says so); with
    ``set_zero``, leave motor mode and set the zero first, then wait ``zero_wait_s``.  Each
    tick: one torque command; a tick with no fresh reply polls with enter motor mode (the
    vendor's way to read the state without a command).  Shutdown: the nearest code to zero
    torque, then exit motor mode.  The reply's own velocity and torque are kept
    (:attr:`last_reply`) for the log and the views, never for the law; its torque is held
    to the command within ``torque_band`` N m."""

    name = "mit"
    direction_fix = "the motor's direction in its vendor's tool, or the sign of the reference"
    clamps = False  # the motor's only limit is T_MAX, which the torque limit stays within

    def __init__(
        self,
        codec: MitCodec,
        set_zero: bool = False,
        zero_wait_s: float = 1.5,
        torque_band: float | None = None,
    ) -> None:
        super().__init__(codec.reply_name)
        self.codec = codec
        self.quantum = codec.t_step
        self.set_zero = set_zero
        self.zero_wait_s = zero_wait_s
        self.measured_band = 0.05 * codec.ranges.t_max if torque_band is None else torque_band
        # how much nearer a reply's torque must be to a frame's command to tell it that
        # frame's (the replies' placement): beyond its noise, and beyond a step of its code
        self.margin = max(1.5 * self.quantum, 0.5 * self.measured_band)
        self.damiao = codec.firmware.family == "damiao"
        self.last_reply: MitReply | None = None
        self._reply_id = codec.reply_id
        self._motor_id = codec.motor_id
        self._shared = codec.reply_id == codec.motor_id  # replies on the motor's own id
        self._specials = {codec.special(ENTER): ENTER_KIND, codec.special(EXIT): EXIT_KIND}
        self._zero = codec.special(ZERO)
        self._others = {self._zero, codec.special(CLEAR)}

    def reported(self) -> dict[str, float]:
        r = self.last_reply
        if r is None:
            return {}
        said = {"speed": r.velocity, "torque": r.torque}
        for key in ("temperature", "voltage", "rotor_temperature"):
            value = getattr(r, key)
            if value is not None:
                said[key] = float(value)
        return said

    def kind(self, msg: can.Message) -> str | None:
        if msg.arbitration_id != self._motor_id or msg.is_extended_id:
            return None
        data = bytes(msg.data)
        if self._shared and self._is_reply(msg, data):
            return None
        kind = self._specials.get(data)
        if kind == ENTER_KIND and self.enter_at is not None and self.exit_at is None:
            return POLL  # enter again while in motor mode: a poll
        if kind is not None:
            return kind
        return OTHER if data in self._others or len(data) != 8 else COMMAND

    def startup(self) -> list[Frame]:
        self._restart()
        if self.set_zero:  # taken outside motor mode only: leave it first, then wait out the flash
            self.startup_wait_s = self.zero_wait_s
            wait = self.zero_wait_s
            self.waiting_for = f"its enter frame came while it wrote its zero? mit.zero_wait_s is {wait:g} s"
            self.startup_wait_for = (
                f"setting the motor's zero: it writes it to flash and is silent meanwhile; waiting "
                f"{self.zero_wait_s:g} s (mit.zero_wait_s) before entering motor mode"
            )
            return [
                self._out((self._motor_id, self.codec.special(EXIT)), OTHER),
                self._out((self._motor_id, self._zero), OTHER),
            ]
        self.startup_wait_s = 0.0
        return self.startup_after()

    def startup_after(self) -> list[Frame]:
        if self.set_zero:
            self._reset()  # the replies to the exit and the zero are behind: the enter is frame 0
        return [self._out((self._motor_id, self.codec.special(ENTER)), ENTER_KIND)]

    def clear_fault(self) -> list[Frame]:
        """Damiao's clear-error frame; MIT mode elsewhere has none (a power cycle clears)."""
        if not self.damiao:
            return []
        frame = self._out((self._motor_id, self.codec.special(CLEAR)), OTHER)
        self.cleared()
        return [frame]

    def command(self, torque: float, sample: int) -> list[Frame]:
        """``torque``: quantised already, as the motor decodes it (the stop's own: its nearest)."""
        return [self._out((self._motor_id, self.codec.torque(torque)), COMMAND, sample, torque)]

    def poll(self) -> list[Frame]:
        """Enter motor mode again: the vendor's way to read the state without a command."""
        return [self._out((self._motor_id, self.codec.special(ENTER)), POLL)]

    def shutdown(self) -> list[Frame]:
        return [
            *self.command(self.codec.quantize(0.0), max(self.replied, 0)),
            self._out((self._motor_id, self.codec.special(EXIT)), EXIT_KIND),
        ]

    def commanded(self, msg: can.Message) -> float | None:
        if self.kind(msg) != COMMAND:
            return None
        return self.codec.decode_command(self.codec.command_fields(msg.data))[4]

    def sent(self, msg: can.Message) -> None:
        if not self.counting and self.kind(msg) == COMMAND:  # a listener: the torque it saw sent
            torque = self.codec.decode_command(self.codec.command_fields(msg.data))[4]
            self._count(COMMAND, self.replied, torque)
            self.stamp(float(msg.timestamp))
            return
        super().sent(msg)

    def _is_reply(self, msg: can.Message, data: bytes) -> bool:
        """On an id both directions share, whether a frame a listener saw is the motor's
        reply: by its length where it is not a command's, else by the log's direction."""
        length = self.codec.firmware.reply_length
        if length != 8:
            return len(data) == length
        special = data in self._specials or data in self._others
        return bool(msg.is_rx) and not self.counting and not special

    def stops(self, msg: can.Message) -> bool:
        return msg.arbitration_id == self._motor_id and bytes(msg.data) == self.codec.special(EXIT)

    def handle(self, msg: can.Message) -> Event | None:
        if msg.arbitration_id != self._reply_id or msg.is_extended_id:
            return None
        data = msg.data
        if not self.codec.owns(data):  # another motor's reply, on the same master id
            return None
        if self._shared:  # a frame to the motor that a listener saw is not a reply
            raw = bytes(data)
            command = len(raw) == 8 != self.codec.firmware.reply_length
            if command or raw in self._specials or raw in self._others:
                return None
        reply = self.codec.decode_reply(data)
        # the torque it reports tells the frame it answers, once commands go out
        said = reply.torque if self.enter_at is not None else None
        n = self.placed(data, float(msg.timestamp), said, self.margin)
        if n < 0:  # a frame written off answered late: its sample has passed
            return None
        if reply.position_code in (0, 0xFFFF):
            raise FrameError(
                f"{self.codec.reply_name}: position at the end of its range (±{self.codec.ranges.p_max:g} "
                "rad): the axis is outside the motor's P_MAX, where the code saturates or wraps"
            )
        self.last_reply = reply
        return self.position(reply.position, n, data, self._state(reply, n))

    def _state(self, reply: MitReply, n: int) -> State:
        if reply.status is not None:  # Damiao: the reply says the state
            if reply.status == DAMIAO_ENABLED:
                return self._enabled(reply, n)
            if reply.status == DAMIAO_DISABLED:
                return State(DriveState.DISABLED, detail="disabled (state 0)")
            return State(DriveState.FAULT, damiao_text(reply.status))
        if reply.error:
            return State(DriveState.FAULT, error_text(reply.error))
        if self.exit_at is not None and n >= self.exit_at:
            return State(DriveState.DISABLED, detail="exit motor mode")
        if self.enter_at is None or n < self.enter_at:
            return State(DriveState.DISABLED, detail="not in motor mode")
        return self._enabled(reply, n)

    def _enabled(self, reply: MitReply, n: int) -> State:
        """Enabled, with the reply's torque and the command the motor held over its sample
        (the one before frame ``n``: a frame's reply is built before it takes the frame), and
        the one before that, from which its filtered current may still be settling."""
        if n <= (self.enter_at if self.enter_at is not None else 0):
            return State(DriveState.ENABLED)
        return State(
            DriveState.ENABLED,
            applied_torque=reply.torque,
            commanded=self.held_torque(n - 1),
            settling_from=self.held_torque(n - 2),
        )

    def quantize(self, torque: float) -> float:
        return self.codec.quantize(torque)

    def check_torque_limit(self, limit: float) -> None:
        t = self.codec.ranges.t_max
        if not 0.0 < limit <= t:
            raise ConfigError(f"torque limit {limit:g} N m is beyond the motor's T_MAX of {t:g} N m")

    def receive_ids(self) -> list[int]:
        return [self._reply_id]

    def send_ids(self) -> list[int]:
        return [self._motor_id]

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        return [(8, 1.0), (self.codec.firmware.reply_length, 1.0)]

    def message_name(self, arbitration_id: int) -> str:
        return self.codec.db.names.get(arbitration_id) or super().message_name(arbitration_id)
