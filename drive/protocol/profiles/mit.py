"""MIT mode, the Mini Cheetah actuator's protocol, as a drive profile: the one description
both the controller's profile and the emulated motor use.

``dbc/mit.dbc`` holds the frames: a command of five raw codes (position, velocity, kp,
kd, feedforward torque) on the motor's id, and a reply of the motor id, position, velocity
and torque (CubeMars's 8-byte reply adds temperature and an error code) on the master id.
Each code is a linear map over the motor's own range (:class:`MitRanges`; the named
presets are their vendors' figures).  The special frames (enter and exit motor mode, set
zero) are values of the command frame.

Torque goes through ``t_ff`` with kp = kd = 0.  The protocol has no counter and no
sample: a motor replies once to every frame it takes, so drive time is the count of
frames sent, and a reply is placed at the newest one's sample; a second reply to one
frame is refused.  A torque of exactly zero has no code (4095 steps over [-T_MAX,
T_MAX]): the nearest is T_MAX/4095 off, and every stop ends in exit motor mode.
"""

from __future__ import annotations

from typing import NamedTuple

import can

from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import Event, Frame, State
from drive.protocol.replies import COMMAND, OTHER, POLL, OneReplyEach
from drive.protocol.replies import ENTER as ENTER_KIND
from drive.protocol.replies import EXIT as EXIT_KIND
from drive.protocol.states import DriveState

MIT_DBC = builtin_dbc("mit.dbc")
NODE_IDS: tuple[int, int] = (1, 127)  # motor ids; the reply goes to the master id (0 by default)
# t_ff codes of the special frames, every other field at its maximum
ENTER, EXIT, ZERO = 0xFFC, 0xFFD, 0xFFE
SPECIAL = {ENTER: "enter motor mode", EXIT: "exit motor mode", ZERO: "set zero"}
REPLY_LENGTHS = (6, 8)  # Mini Cheetah / 6-byte AK firmware; CubeMars's with temperature and error


class MitRanges(NamedTuple):
    """A motor's ranges: position, velocity and torque over [-max, max] (rad, rad/s, N m),
    kp over [0, kp_max] (N m/rad) and kd over [0, kd_max] (N m s/rad)."""

    p_max: float
    v_max: float
    t_max: float
    kp_max: float = 500.0
    kd_max: float = 5.0


# CubeMars, "AK Series Actuator Driver Manual" V1.0.8, section 5.3 (MIT power mode), the
# table of ranges by module; its sixth column (AK80-80) is left out: its heading does not
# match the module it is printed under.  Every AK module: P ±12.5 rad, Kp 0-500, Kd 0-5.
PRESETS: dict[str, MitRanges] = {
    "ak10-9": MitRanges(12.5, 50.0, 65.0),
    "ak60-6": MitRanges(12.5, 45.0, 15.0),
    "ak70-10": MitRanges(12.5, 50.0, 25.0),
    "ak80-6": MitRanges(12.5, 76.0, 12.0),
    "ak80-9": MitRanges(12.5, 50.0, 18.0),
}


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
    motor_id: int
    position: float  # rad
    velocity: float  # rad/s
    torque: float  # N m
    temperature: int | None  # deg C, in the 8-byte reply
    error: int | None  # 0: no fault, in the 8-byte reply
    position_code: int


class MitDatabase(NodeMessages):
    """The two messages of ``dbc/mit.dbc`` on one motor's ids."""

    def __init__(self, motor_id: int, reply_id: int) -> None:
        super().__init__(MIT_DBC, ("MIT_Command", "MIT_Reply"), "MIT mode")
        self._set_ids({"MIT_Command": motor_id, "MIT_Reply": reply_id})


class MitCodec:
    """The frames of one motor at ``motor_id``, replying on ``reply_id``, with ``ranges``."""

    def __init__(self, motor_id: int, ranges: MitRanges, reply_id: int = 0) -> None:
        low, high = NODE_IDS
        if not low <= motor_id <= high:
            raise ConfigError(f"MIT motor id: expected a number from {low} to {high}, got {motor_id}")
        if reply_id == motor_id:
            raise ConfigError(f"MIT reply_id {reply_id} is the motor's own id: expected the master id")
        self.db = db = MitDatabase(motor_id, reply_id)
        self.motor_id = motor_id
        self.reply_id = reply_id
        self.ranges = ranges
        m = db.messages
        self._command = Layout(m["MIT_Command"], ("P_des", "V_des", "Kp", "Kd", "T_ff"))
        self._reply = Layout(m["MIT_Reply"], [s.name for s in m["MIT_Reply"].signals])
        self._zero_kp = to_code(0.0, 0.0, ranges.kp_max, 12)
        self._mid = (
            to_code(0.0, -ranges.p_max, ranges.p_max, 16),
            to_code(0.0, -ranges.v_max, ranges.v_max, 12),
        )
        self.t_step = 2 * ranges.t_max / 4095

    def special(self, code: int) -> bytes:
        """The frame of a special request (``ENTER``, ``EXIT``, ``ZERO``)."""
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

    def reply(
        self, position: float, velocity: float, torque: float, length: int, temperature: int, error: int
    ) -> bytes:
        r = self.ranges
        codes = (
            self.motor_id,
            to_code(position, -r.p_max, r.p_max, 16),
            to_code(velocity, -r.v_max, r.v_max, 12),
            to_code(torque, -r.t_max, r.t_max, 12),
            temperature,
            error,
        )
        return self._reply.encode(codes)[:length]

    def decode_reply(self, data: bytes | bytearray) -> MitReply:
        n = len(data)
        if n not in REPLY_LENGTHS:
            raise FrameError(f"MIT_Reply (0x{self.reply_id:03X}): length {n}, expected 6 or 8")
        motor, p, v, t, temp, err = self._reply.decode(bytes(data).ljust(8, b"\0"))
        r = self.ranges
        return MitReply(
            int(motor),
            from_code(p, -r.p_max, r.p_max, 16),
            from_code(v, -r.v_max, r.v_max, 12),
            from_code(t, -r.t_max, r.t_max, 12),
            int(temp) if n == 8 else None,
            int(err) if n == 8 else None,
            int(p),
        )


class MitProfile(OneReplyEach):
    """One MIT-mode motor (drive time: :mod:`drive.protocol.replies`).  Start-up: enter
    motor mode, Enabled at its first reply (set zero only where asked, before it).  Each
    tick: one torque command; a tick with no fresh reply polls with enter motor mode (the
    vendor's way to read the state without a command).  Shutdown: the nearest code to
    zero torque, then exit motor mode.  The reply's own velocity and torque are kept
    (:attr:`last_reply`) for the log and the views, never for the law."""

    name = "mit"
    direction_fix = "the motor's direction in its vendor's tool, or the sign of the reference"

    def __init__(self, codec: MitCodec, set_zero: bool = False) -> None:
        super().__init__("MIT_Reply")
        self.codec = codec
        self.quantum = codec.t_step
        self.set_zero = set_zero
        self.last_reply: MitReply | None = None
        self._reply_id = codec.reply_id
        self._motor_id = codec.motor_id
        self._specials = {codec.special(ENTER): ENTER_KIND, codec.special(EXIT): EXIT_KIND}
        self._zero = codec.special(ZERO)

    def reported(self) -> dict[str, float]:
        r = self.last_reply
        if r is None:
            return {}
        said = {"speed": r.velocity, "torque": r.torque}
        if r.temperature is not None:
            said["temperature"] = float(r.temperature)
        return said

    def kind(self, msg: can.Message) -> str | None:
        if msg.arbitration_id != self._motor_id or msg.is_extended_id:
            return None
        data = bytes(msg.data)
        kind = self._specials.get(data)
        if kind == ENTER_KIND and self.enter_at is not None and self.exit_at is None:
            return POLL  # enter again while in motor mode: a poll
        if kind is not None:
            return kind
        return OTHER if data == self._zero or len(data) != 8 else COMMAND

    def startup(self) -> list[Frame]:
        self._reset()
        zero = [self._out((self._motor_id, self._zero), OTHER)] if self.set_zero else []
        return [*zero, self._out((self._motor_id, self.codec.special(ENTER)), ENTER_KIND)]

    def command(self, torque: float, sample: int) -> list[Frame]:
        return [self._out((self._motor_id, self.codec.torque(torque)), COMMAND, sample)]

    def poll(self) -> list[Frame]:
        """Enter motor mode again: the vendor's way to read the state without a command."""
        return [self._out((self._motor_id, self.codec.special(ENTER)), POLL)]

    def shutdown(self) -> list[Frame]:
        return [
            *self.command(0.0, max(self.replied, 0)),
            self._out((self._motor_id, self.codec.special(EXIT)), EXIT_KIND),
        ]

    def commanded(self, msg: can.Message) -> float | None:
        if self.kind(msg) != COMMAND:
            return None
        return self.codec.decode_command(self.codec.command_fields(msg.data))[4]

    def stops(self, msg: can.Message) -> bool:
        return msg.arbitration_id == self._motor_id and bytes(msg.data) == self.codec.special(EXIT)

    def handle(self, msg: can.Message) -> Event | None:
        if msg.arbitration_id != self._reply_id or msg.is_extended_id:
            return None
        data = msg.data
        if not data or data[0] != self._motor_id:  # another motor's reply, on the same master id
            return None
        reply = self.codec.decode_reply(data)
        n = self.placed(data, float(msg.timestamp))
        if reply.position_code in (0, 0xFFFF):
            raise FrameError(
                f"MIT_Reply: position at the end of its range (±{self.codec.ranges.p_max:g} rad): "
                "the axis is outside the motor's P_MAX, where the code saturates or wraps"
            )
        self.last_reply = reply
        return self.position(reply.position, n, data, self._state(reply, n))

    def _state(self, reply: MitReply, n: int) -> State:
        if reply.error:
            return State(DriveState.FAULT, f"error code {reply.error}")
        if self.exit_at is not None and n >= self.exit_at:
            return State(DriveState.DISABLED, detail="exit motor mode")
        if self.enter_at is None or n < self.enter_at:
            return State(DriveState.DISABLED, detail="not in motor mode")
        return State(DriveState.ENABLED)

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
        return [(8, 1.0), (8, 1.0)]

    def message_name(self, arbitration_id: int) -> str:
        return self.codec.db.names.get(arbitration_id) or super().message_name(arbitration_id)
