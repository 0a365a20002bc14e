"""The emulated moteus: its register protocol over CAN FD, written from mjbots's published
references (docs/protocol/can.md: ids and subframes; docs/protocol/registers.md: the
registers and their integer mappings), not from the ``moteus`` package the controller
uses, so that each checks the other.

A frame to the drive is ``prefix << 16 | source << 8 | destination`` (bit 15 of it set:
reply wanted); its data is subframes: write (0x00 + 4 type + count), read (0x10 + ...),
NOP (0x50).  Writing mode 10 (position) enables the drive; with kp and kd scale 0 its
torque is the feedforward torque (the emulated drive plays the torque loop alone: other
scales are refused with a write error).  Writing mode 0 stops it and clears a fault, as
the firmware does.  Each read is answered in the type it asks for, in one reply frame to
``destination << 8 | source``; a register it does not have, with a read error.  The
watchdog's expiry is mode 11 (timeout); another fault is mode 1 with ``fault_code``.
"""

from __future__ import annotations

import math
import struct

import can
from can.util import dlc2len, len2dlc

from drive.base.canid import EXTENDED, FD
from drive.core.units import TWO_PI
from drive.errors import FrameError
from drive.protocol.profile import Frame
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import MoteusDrive
from emulator.drives.side import Act, Action, DriveSide

INT8, INT16, INT32, F32 = 0, 1, 2, 3
FORMATS = ("<b", "<h", "<i", "<f")
SIZES = (1, 2, 4, 4)
# the integer mappings, by register kind: the value of one LSB as int8, int16, int32
POSITION = (0.01, 0.0001, 0.00001)  # revolutions
VELOCITY = (0.1, 0.00025, 0.00001)  # Hz
TORQUE = (0.5, 0.01, 0.001)  # N m
SCALE = (1 / 127, 1 / 32767, 1 / 2147483647)  # kp/kd scale, PWM
VOLTAGE = (0.5, 0.1, 0.001)  # V
TEMPERATURE = (1.0, 0.1, 0.001)  # deg C
TIME = (0.01, 0.001, 0.000001)  # s
CURRENT = (1.0, 0.1, 0.001)  # A
PLAIN = (1.0, 1.0, 1.0)  # mode, fault, flags
KINDS = {
    0x000: PLAIN,
    0x001: POSITION,
    0x002: VELOCITY,
    0x003: TORQUE,
    0x004: CURRENT,
    0x005: CURRENT,
    0x006: POSITION,
    0x00A: TEMPERATURE,
    0x00B: PLAIN,
    0x00C: PLAIN,
    0x00D: VOLTAGE,
    0x00E: TEMPERATURE,
    0x00F: PLAIN,
    0x020: POSITION,
    0x021: VELOCITY,
    0x022: TORQUE,
    0x023: SCALE,
    0x024: SCALE,
    0x025: TORQUE,
    0x026: POSITION,
    0x027: TIME,
    0x028: VELOCITY,
    0x029: VELOCITY,  # acceleration: revolutions/s^2, its own LSBs below
}
ACCEL = (0.05, 0.001, 0.00001)
WRITABLE = set(range(0x020, 0x030)) | {0x000}
NOP = 0x50
WRITE_ERROR, READ_ERROR = 0x30, 0x31
POSITION_MODE, STOPPED, FAULTED, TIMEOUT = 10, 0, 1, 11


def varuint(data: bytes, i: int) -> tuple[int, int]:
    """A varuint at ``data[i]``: its value and where the next field starts."""
    value, shift = 0, 0
    for _ in range(5):
        if i >= len(data):
            raise FrameError("moteus frame: a varuint runs past the end of the frame")
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, i
        shift += 7
    raise FrameError("moteus frame: a varuint longer than 5 bytes")


def put_varuint(value: int) -> bytes:
    out = bytearray()
    while True:
        b = value & 0x7F
        value >>= 7
        out.append(b | (0x80 if value else 0))
        if not value:
            return bytes(out)


def decode(register: int, kind: int, raw: int | float) -> float:
    """A written value, as the register's mapping reads it (NaN: the maximally negative integer)."""
    if kind == F32:
        return float(raw)
    if raw == -(1 << (8 * SIZES[kind] - 1)):
        return math.nan
    lsb = ACCEL if register == 0x029 else KINDS.get(register, PLAIN)
    return raw * lsb[kind]


def encode(register: int, kind: int, value: float) -> bytes:
    """A register's value in the type a read asks for."""
    if kind == F32:
        return struct.pack("<f", value)
    bits = 8 * SIZES[kind]
    low, high = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if math.isnan(value):
        return struct.pack(FORMATS[kind], low)
    lsb = KINDS.get(register, PLAIN)[kind]
    code = max(low + 1, min(high, round(value / lsb)))  # the most negative is reserved
    return struct.pack(FORMATS[kind], code)


class MoteusSide(DriveSide):
    command_clocked = True
    extended = True
    hold: int | None = None  # it holds the last command until its watchdog

    def __init__(
        self, node_id: int, q: float, settings: MoteusDrive | None = None, voltage: float = 24.0
    ) -> None:
        s = settings or MoteusDrive()
        self.node_id = node_id
        self.prefix = s.prefix
        self.q = q  # rad a count of the emulated encoder
        self.fault_code = s.fault_code  # mode 1's fault code for a fault that is not the watchdog's
        self.voltage = voltage
        nan = math.nan
        self.position_min = nan if s.position_min is None else s.position_min  # revolutions
        self.position_max = nan if s.position_max is None else s.position_max
        self.max_velocity = nan if s.max_velocity is None else s.max_velocity  # Hz
        self.limits = any(v is not None for v in (s.position_min, s.position_max, s.max_velocity))
        self.limit_code = 0  # what limited the torque over the last sample (0: nothing)
        self.state = DriveState.DISABLED
        self.fault = FaultCode.NONE
        self.preparing: int | None = None  # the mode (2, 3, 4) it passes on its way to position mode
        self.parsed = STOPPED  # the mode as the frame was parsed: what its reply says
        self.written: dict[int, float] = {}  # the command registers of the last frame
        self.reads: list[tuple[int, int, int]] = []  # (kind, start, count) of the last frame
        self.errors: list[tuple[int, int, int]] = []  # (subframe, register, error) to reply
        self.reply_to: int | None = None  # the source of a frame that asked for a reply
        self.owed = False
        self.scales_refused = 0

    def mode(self) -> int:
        if self.preparing is not None:
            return self.preparing
        if self.state == DriveState.ENABLED:
            return POSITION_MODE
        if self.state == DriveState.FAULT:
            return TIMEOUT if self.fault == FaultCode.WATCHDOG else FAULTED
        return STOPPED

    def _prepare(self) -> bool:
        """One stage of the way from stopped to position mode a frame; True once there."""
        if self.preparing is None:
            return False
        if self.preparing == 4:
            self.preparing = None
            return True
        self.preparing += 1
        return False

    def action(self, msg: can.Message, sample: int) -> Action | None:
        arb = msg.arbitration_id
        if arb & 0x7F != self.node_id or arb >> 16 != self.prefix:  # another's, or another prefix's
            return None
        self.reply_to = (arb >> 8) & 0x7F if arb & 0x8000 else None
        self._parse(bytes(msg.data))
        self.owed = self.reply_to is not None and bool(self.reads or self.errors)
        # the reply is built as the frame is parsed: the state before the frame takes effect
        self.parsed = self.mode()
        ready = self._prepare()
        mode = self.written.get(0x000)
        if mode is None:
            return Action(Act.ENABLE if ready else Act.OTHER)
        if mode == STOPPED:
            self.preparing = None
            return Action(Act.CLEAR_FAULT if self.state == DriveState.FAULT else Act.DISABLE)
        if mode != POSITION_MODE:
            self.errors.append((WRITE_ERROR, 0x000, 1))
            self.owed = self.reply_to is not None
            return Action(Act.OTHER)
        kp, kd = self.written.get(0x023, 1.0), self.written.get(0x024, 1.0)  # unspecified: 1.0
        if kp != 0.0 or kd != 0.0:
            self.scales_refused += 1
            self.errors.append((WRITE_ERROR, 0x023, 1))
            self.owed = self.reply_to is not None
            raise FrameError(
                f"moteus position command with kp_scale {kp:g}, kd_scale {kd:g}: the emulated moteus "
                "plays torque through the feedforward alone (kp_scale = kd_scale = 0)"
            )
        torque = self.written.get(0x022, 0.0)
        if math.isnan(torque):
            torque = 0.0
        limit = self.written.get(0x025, math.nan)
        if not math.isnan(limit):
            torque = max(-limit, min(limit, torque))
        if self.state == DriveState.DISABLED:
            if ready:
                return Action(Act.ENABLE, torque, None)  # the node enables, then takes the torque
            if self.preparing is None and self.state == DriveState.DISABLED:
                self.preparing = 2  # from stopped, on its way: modes 2 to 4 on the next frames
            return Action(Act.OTHER)
        return Action(Act.TORQUE, torque, None)

    def limited(self, torque: float, velocity: float, position: float) -> float:
        """Position mode's own limits: the torque that would speed it past servo.max_velocity,
        or push it further past servopos.position_min/max, is cut (rad/s, rad in)."""
        hz, rev = velocity / TWO_PI, position / TWO_PI
        code = 0
        if abs(hz) > self.max_velocity and torque * hz > 0.0:
            torque, code = 0.0, 96
        if (rev < self.position_min and torque < 0.0) or (rev > self.position_max and torque > 0.0):
            torque, code = 0.0, 103
        self.limit_code = code
        return torque

    def _parse(self, data: bytes) -> None:
        self.written, self.reads, self.errors = {}, [], []
        i, n = 0, len(data)
        while i < n:
            t = data[i]
            i += 1
            if t == NOP:
                continue
            group, kind, count = t & 0xF0, (t >> 2) & 3, t & 3
            if group not in (0x00, 0x10):
                raise FrameError(f"moteus frame: subframe 0x{t:02X} is not one a drive takes")
            if not count:
                count, i = varuint(data, i)
            start, i = varuint(data, i)
            if group == 0x10:
                self.reads.append((kind, start, count))
                continue
            size = SIZES[kind]
            if i + size * count > n:
                raise FrameError("moteus frame: a write runs past the end of the frame")
            for k in range(count):
                register = start + k
                (raw,) = struct.unpack_from(FORMATS[kind], data, i)
                i += size
                if register not in WRITABLE:
                    self.errors.append((WRITE_ERROR, register, 1))
                    continue
                self.written[register] = decode(register, kind, raw)

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        if not self.owed or self.reply_to is None:
            return None
        self.owed = False
        values = self._registers(counts * self.q / TWO_PI, velocity / TWO_PI, self.measured)  # measured
        out = bytearray()
        for kind, start, count in self.reads:
            have = [r for r in range(start, start + count) if r in values]
            for r in range(start, start + count):
                if r not in values:
                    out += bytes([READ_ERROR]) + put_varuint(r) + put_varuint(1)
            if not have:
                continue
            out += bytes([0x20 | kind << 2 | (count if count <= 3 else 0)])
            if count > 3:
                out += put_varuint(count)
            out += put_varuint(start)
            for r in range(start, start + count):
                out += encode(r, kind, values.get(r, 0.0))
        for group, register, error in self.errors:
            out += bytes([group]) + put_varuint(register) + put_varuint(error)
        out += bytes([NOP]) * (dlc2len(len2dlc(len(out))) - len(out))
        arb = self.prefix << 16 | self.node_id << 8 | self.reply_to
        return arb | FD | (EXTENDED if arb > 0x7FF else 0), bytes(out)

    def _registers(self, position: float, velocity: float, torque: float) -> dict[int, float]:
        """What a read can have, in the registers' units (revolutions, Hz, N m): the mode and
        fault as the frame was parsed, the measurements now."""
        mode = self.parsed
        fault = self.fault_code if mode == FAULTED else self.limit_code if mode == POSITION_MODE else 0
        return {
            0x000: mode,
            0x001: position,
            0x002: velocity,
            0x003: torque,
            0x004: 0.0,
            0x005: 0.0,
            0x006: 0.0,
            0x00A: 30.0,
            0x00B: 0.0,
            0x00C: 0.0,
            0x00D: self.voltage,
            0x00E: 30.0,
            0x00F: fault,
        }

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        self.state, self.fault = state, fault  # told in the next reply's mode and fault
        return []
