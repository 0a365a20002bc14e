"""mjbots moteus as a drive profile: its register protocol over CAN FD, every frame built
and every reply parsed by mjbots's own ``moteus`` package (``pip install
'friction-drive[moteus]'``).

Ids (mjbots's CAN reference): a command goes on ``prefix << 16 | (0x80 | source) << 8 |
destination`` (29-bit, as the id is above 0x7FF; 0x80: a reply is asked for), its reply on
``destination << 8 | source``.  Torque goes through position mode with kp_scale =
kd_scale = 0, the position command unset (NaN) and velocity 0: the feedforward torque is
the torque.  Each command queries mode, position, velocity, torque, voltage, temperature
and fault; the reply says the mode, which is the state (10 position: Enabled; 0 stopped:
Disabled; 1 fault, 11 timeout: Fault).  Drive time is the count of frames, one reply to
each (:mod:`drive.protocol.replies`); a tick with no fresh reply sends a query.

The firmware builds a reply as it parses the frame (mjlib's ``micro_server.cc``): the
reply tells the state before the frame takes effect, and from stopped the drive passes
modes 2 to 4 before 10 on later cycles.  So the start-up is a position command at zero
torque, repeated while the reply says stopped or preparing; the reply to a stop still
says the mode it stopped from, so a query follows, and its reply tells a stop taken (mode
0) from one not taken.  A fault from before is cleared, where asked, by a stop, as
``moteus.Controller.set_stop`` does.  In position mode the fault register names what
limits the torque (codes 96 to 103: velocity, power, voltage, current, temperature,
position limits): the run stops on it, named, or (``limits: count``) counts it.  Every stop
ends in a stop (mode 0): no torque.
"""

from __future__ import annotations

import math
from typing import Any

import can
from can.util import dlc2len, len2dlc

from drive.base.canid import EXTENDED, FD, ID_MASK
from drive.core.units import TWO_PI, float32
from drive.errors import ConfigError, FrameError
from drive.protocol.busload import BusFrame
from drive.protocol.profile import Event, Frame, State
from drive.protocol.replies import COMMAND, ENTER, EXIT, OTHER, POLL, OneReplyEach
from drive.protocol.states import DriveState

NODE_IDS: tuple[int, int] = (1, 126)  # 0x7F is the broadcast address (mjlib/multiplex/format.h)
MODES = {
    0: "stopped",
    1: "fault",
    2: "preparing",
    3: "preparing",
    4: "preparing",
    10: "position",
    11: "timeout",
}
POSITION_MODE, STOPPED, FAULTED, TIMEOUT = 10, 0, 1, 11
PREPARING = (2, 3, 4)
# Fault codes, by the register reference (register 0x00f)
FAULTS = {
    32: "calibration fault",
    33: "motor driver fault",
    34: "over voltage",
    35: "encoder fault",
    36: "motor not configured",
    37: "pwm cycle overrun",
    38: "over temperature",
    39: "outside limit",
    40: "under voltage",
    41: "config changed",
    42: "theta invalid",
    43: "position invalid",
    44: "driver enable fault",
    45: "stop position deprecated",
    46: "timing violation",
    47: "bemf feedforward no accel",
    48: "invalid limits",
    49: "position control error",
    50: "velocity control error",
}
# Codes the fault register holds in position mode, without a fault: what limits the torque
# (docs/protocol/registers.md, register 0x00f)
LIMITS = {
    96: "servo.max_velocity",
    97: "servo.max_power_W",
    98: "the maximum system voltage",
    99: "servo.max_current_A",
    100: "servo.fault_temperature",
    101: "servo.motor_fault_temperature",
    102: "the commanded maximum torque",
    103: "servopos.position_min or servopos.position_max",
}
PAD = 0x50  # a NOP subframe: the padding to a CAN FD length


def fault_text(code: int) -> str:
    return f"fault {code} ({FAULTS[code]})" if code in FAULTS else f"fault {code}"


def limit_text(code: int) -> str:
    return f"torque limited by {LIMITS[code]} (code {code})"


def load_moteus() -> Any:
    """mjbots's package, or a one-line error that says how to install it."""
    try:
        import moteus  # type: ignore[import-untyped]
    except ImportError:
        raise ConfigError(
            "profile moteus builds its frames with mjbots's moteus package: "
            "pip install 'friction-drive[moteus]'"
        ) from None
    return moteus


def padded(data: bytes) -> bytes:
    """``data`` padded with NOPs to the next length a CAN FD DLC gives (as the package's
    transports pad)."""
    return data + bytes([PAD]) * (dlc2len(len2dlc(len(data))) - len(data))


class MoteusProfile(OneReplyEach):
    name = "moteus"
    direction_fix = "motor.unwrapped_position_scale's sign (moteus_tool), or swap two motor phases"
    extended = True
    fd = True
    answers = True  # a start-up command again while the drive prepares

    def __init__(self, node_id: int, source_id: int = 0, prefix: int = 0, limits: str = "stop") -> None:
        super().__init__("moteus reply")
        low, high = NODE_IDS
        if not low <= node_id <= high:
            raise ConfigError(f"moteus node_id: expected a number from {low} to {high}, got {node_id}")
        moteus = load_moteus()
        self._moteus = moteus
        self.controller = moteus.Controller(id=node_id, source_can_id=source_id, can_prefix=prefix)
        self.node_id = node_id
        arb = prefix << 16 | (0x80 | source_id) << 8 | node_id
        self._command_key = arb | FD | (EXTENDED if arb > 0x7FF else 0)
        reply = node_id << 8 | source_id | prefix << 16
        self._reply_id = reply
        self._reply_extended = reply > 0x7FF
        self._reply_key = reply | (EXTENDED if reply > 0x7FF else 0)
        self._again = False  # the last reply said the drive prepares: send the start-up again
        self._query = False  # the reply to a stop told the mode before it: ask again
        self._enabled = False  # position mode reached since the start-up
        self.count_limits = limits == "count"
        self.limited: dict[int, int] = {}  # replies by the limit code they held
        self.last_values: dict[int, Any] = {}  # the newest reply's registers, for the log's views

    # --- frames out --------------------------------------------------------------------

    def _frame(self, command: Any) -> Frame:
        return self._command_key, padded(bytes(command.data))

    def _position(self, torque: float) -> Frame:
        return self._frame(
            self.controller.make_position(
                position=math.nan,
                velocity=0.0,
                feedforward_torque=torque,
                kp_scale=0.0,
                kd_scale=0.0,
                query=True,
            )
        )

    def startup(self) -> list[Frame]:
        self._restart()
        self._again = self._query = self._enabled = False
        return [self._out(self._position(0.0), ENTER)]

    def outbox(self) -> list[Frame]:
        if self._query:
            self._query = False
            return self.poll()
        if not self._again:
            return []
        self._again = False
        return [self._out(self._position(0.0), OTHER)]

    def command(self, torque: float, sample: int) -> list[Frame]:
        return [self._out(self._position(torque), COMMAND, sample)]

    def poll(self) -> list[Frame]:
        return [self._out(self._frame(self.controller.make_query()), POLL)]

    def shutdown(self) -> list[Frame]:
        return [
            *self.command(0.0, max(self.replied, 0)),
            self._out(self._frame(self.controller.make_stop(query=True)), EXIT),
        ]

    def clear_fault(self) -> list[Frame]:
        """A stop: moteus clears its fault when stopped (``set_stop``)."""
        frame = self._out(self._frame(self.controller.make_stop(query=True)), EXIT)
        self.cleared()
        return [frame]

    # --- frames seen -------------------------------------------------------------------

    def _written(self, msg: can.Message) -> dict[int, Any] | None:
        """The registers a frame to this drive writes; None for any other frame."""
        if not msg.is_extended_id or (msg.arbitration_id | EXTENDED | FD) != self._command_key:
            return None
        try:
            written: dict[int, Any] = self._moteus.protocol.parse_registers(bytes(msg.data)).command
        except Exception as exc:  # the package's parser raises several kinds
            raise FrameError(f"moteus command: {type(exc).__name__}: {exc}") from None
        return written

    def reported(self) -> dict[str, float]:
        v = self.last_values
        names = {2: "speed", 3: "torque", 0x00D: "voltage", 0x00E: "temperature"}
        said = {name: float(v[r]) for r, name in names.items() if r in v and v[r] is not None}
        if "speed" in said:
            said["speed"] *= TWO_PI  # Hz at the output
        return said

    def kind(self, msg: can.Message) -> str | None:
        written = self._written(msg)
        if written is None:
            return None
        mode = written.get(0)
        if mode == STOPPED:
            return EXIT
        if mode == POSITION_MODE:
            if self.enter_at is None or self.exit_at is not None:
                return ENTER
            return COMMAND if self._enabled else OTHER  # before position mode: the start-up's again
        return POLL if not written else OTHER

    def commanded(self, msg: can.Message) -> float | None:
        written = self._written(msg)
        if not written or written.get(0) != POSITION_MODE:
            return None
        return float(written.get(0x022, 0.0))

    def stops(self, msg: can.Message) -> bool:
        written = self._written(msg)
        return written is not None and written.get(0) == STOPPED

    def handle(self, msg: can.Message) -> Event | None:
        if msg.arbitration_id != self._reply_id or msg.is_extended_id != self._reply_extended:
            return None
        data = bytes(msg.data)
        try:
            values = self._moteus.protocol.parse_reply(data)
        except Exception as exc:  # the package's parser raises several kinds
            raise FrameError(f"moteus reply: {type(exc).__name__}: {exc}") from None
        mode, position = values.get(0), values.get(1)
        if mode is None or position is None:
            raise FrameError("moteus reply: no mode or position register in it")
        if not math.isfinite(position):
            raise FrameError(f"moteus reply: position {position} is not finite")
        n = self.placed(data, float(msg.timestamp))
        if n < 0:  # a frame written off answered late: its sample has passed
            return None
        self.last_values = values
        mode = int(mode)
        starting = self.enter_at is not None and self.exit_at is None
        if mode == POSITION_MODE and starting:
            self._enabled = True
        # the state before the frame: until position mode, the start-up goes on
        self._again = starting and not self._enabled and (mode == STOPPED or mode in PREPARING)
        value = float(position) * TWO_PI
        if self.exit_at is not None and n == self.exit_at and mode != STOPPED:
            self._query = True  # the stop's own reply tells the mode it stopped from: ask again
            return self.position(value, n, data, None)
        return self.position(value, n, data, self._state(mode, int(values.get(0x00F, 0))))

    def _state(self, mode: int, fault: int) -> State:
        if mode == POSITION_MODE:
            if fault in LIMITS:
                if not self.count_limits:
                    return State(
                        DriveState.FAULT,
                        f"{limit_text(fault)}: it applies less than commanded (moteus.limits: count goes on)",
                    )
                self.limited[fault] = self.limited.get(fault, 0) + 1
            return State(DriveState.ENABLED)
        if mode == FAULTED:
            return State(DriveState.FAULT, fault_text(fault))
        if mode == TIMEOUT:
            return State(
                DriveState.FAULT,
                "timeout (mode 11): no command within its watchdog (servo.default_timeout_s); "
                "a stop clears it",
            )
        return State(DriveState.DISABLED, detail=f"mode {mode} ({MODES.get(mode, 'not position')})")

    def notes(self) -> list[str]:
        if not self.limited:
            return []
        said = ", ".join(f"{limit_text(code)} in {n}" for code, n in sorted(self.limited.items()))
        return [
            f"the moteus limited its torque below the command in {sum(self.limited.values())} replies: {said}"
        ]

    # --- the rest ----------------------------------------------------------------------

    def quantize(self, torque: float) -> float:
        return float32(torque)

    def check_torque_limit(self, limit: float) -> None:
        if not (0.0 < limit < 3.4e38):
            raise ConfigError(f"torque limit {limit} does not fit a float32 feedforward torque")

    def receive_ids(self) -> list[int]:
        return [self._reply_key]

    def send_ids(self) -> list[int]:
        return [self._command_key & ~FD]

    def frames_per_tick(self, telemetry_every: int) -> list[BusFrame]:
        """A position command and its reply, as mjbots's package builds and sizes them: CAN
        FD with BRS, the command on its 29-bit id."""
        command = self.controller.make_position(
            position=math.nan, velocity=0.0, feedforward_torque=0.0, kp_scale=0.0, kd_scale=0.0, query=True
        )
        return [
            BusFrame(len(padded(bytes(command.data))), 1.0, bool(self._command_key & EXTENDED), True, True),
            BusFrame(dlc2len(len2dlc(command.expected_reply_size)), 1.0, self._reply_extended, True, True),
        ]

    def message_name(self, arbitration_id: int) -> str:
        key = arbitration_id & (ID_MASK | EXTENDED)
        if key == self._command_key & ~FD:
            return f"moteus command to {self.node_id}"
        if key == self._reply_key:
            return f"moteus reply from {self.node_id}"
        return super().message_name(arbitration_id)
