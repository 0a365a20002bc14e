"""The emulated MIT-mode motor: a reply to every frame on its id, written from the
protocol as its vendors publish it (``dbc/mit.dbc``, :mod:`drive.protocol.profiles.mit`),
as the firmware family of its settings (``mit.firmware``) behaves.

Enter motor mode enables it, exit disables it; any other frame is a command, applied as
its feedforward torque (kp and kd must be 0: the emulated motor plays the torque loop
only).  Each frame owes one reply of the position, velocity and measured torque at that
moment (lockstep: the frame ends the sample, under the torque held), with what the
firmware adds: CubeMars's temperature (+ its offset) and error code, Katz's bus voltage,
Damiao's state and temperatures.

As the firmware does (bgkatz/motorcontrol, ``fsm.c``):

- set zero is taken outside motor mode only; the motor then writes it to flash and takes
  no frame for ``zero_silence_ms`` (none is answered);
- its CAN timeout (the watchdog) zeroes the command and stays in motor mode, with no error
  code: the replies' torque is what tells it; Damiao's reports state 0xD (communication
  lost) instead, and its clear-error frame clears it.
"""

from __future__ import annotations

import math

import can

from drive.errors import FrameError
from drive.protocol.profile import Frame
from drive.protocol.profiles.mit import (
    CLEAR,
    DAMIAO_DISABLED,
    DAMIAO_ENABLED,
    DAMIAO_LOST_COMM,
    ENTER,
    EXIT,
    SPECIAL,
    ZERO,
)
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import MitMotor
from emulator.drives.side import Act, Action, DriveSide

REQUESTS = {ENTER: Act.ENABLE, EXIT: Act.DISABLE}


class MitSide(DriveSide):
    command_clocked = True
    hold: int | None = None  # the motor holds its last command (until the watchdog)

    def __init__(self, node_id: int, settings: MitMotor, q: float) -> None:
        """``q``: rad a count of the emulated encoder, under the reply's own code."""
        self.codec = settings.codec(node_id)
        self.settings = settings
        self.damiao = self.codec.firmware.family == "damiao"
        self.watchdog_zeroes = not self.damiao  # Katz firmware: the command zeroed, in motor mode still
        default = 0xA if self.damiao else 2  # over-current
        self.fault_code = default if settings.fault_code is None else settings.fault_code
        self.q = q
        self.owed = False  # a frame taken and not replied to yet
        self.offset = 0.0  # rad: the zero set
        self._zero = False  # set zero taken, done at the reply (where the motor stands)
        self.silent_until = -math.inf  # s on its clock: writing the zero to flash until then
        self.state = DriveState.DISABLED
        self.fault = FaultCode.NONE
        self.gains_refused = 0
        self.zeros = 0  # set zero taken
        self.zeros_ignored = 0  # set zero in motor mode, which the firmware ignores

    def action(self, msg: can.Message, sample: int) -> Action | None:
        if msg.arbitration_id != self.codec.motor_id:
            return None
        if self.now() < self.silent_until:  # writing flash: the frame is lost, unanswered
            return None
        self.owed = True  # even a frame refused is answered: the firmware replies to each
        codes = self.codec.command_fields(msg.data)
        if codes[:4] == (0xFFFF, 0xFFF, 0xFFF, 0xFFF) and codes[4] in SPECIAL:
            return self._special(codes[4])
        _, _, kp, kd, torque = self.codec.decode_command(codes)
        if codes[2] or codes[3]:
            self.gains_refused += 1
            raise FrameError(
                f"MIT_Command kp {kp:g}, kd {kd:g}: the emulated motor plays torque through t_ff "
                "alone (kp = kd = 0)"
            )
        return Action(Act.TORQUE, torque, None)

    def _special(self, code: int) -> Action:
        if code == ZERO:
            if self.state == DriveState.ENABLED:  # in motor mode: the firmware ignores it
                self.zeros_ignored += 1
            else:
                self.zeros += 1
                self._zero = True
                self.silent_until = self.now() + self.settings.zero_silence_ms * 1e-3
            return Action(Act.OTHER)
        if code == CLEAR:
            return Action(Act.CLEAR_FAULT if self.damiao else Act.OTHER)
        return Action(REQUESTS[code], 0.0, None)

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        if not self.owed:
            return None
        self.owed = False
        position = counts * self.q
        if self._zero:
            self._zero = False
            self.offset = position
        s = self.settings
        fault = self.state == DriveState.FAULT
        if self.damiao:  # the state in the reply
            if self.state == DriveState.ENABLED:
                status = DAMIAO_ENABLED
            elif fault:
                status = DAMIAO_LOST_COMM if self.fault == FaultCode.WATCHDOG else self.fault_code
            else:
                status = DAMIAO_DISABLED
            data = self.codec.reply(
                position - self.offset, velocity, self.measured, s.temperature, status=status
            )
        else:  # the measured torque and, in fault, its error code
            error = self.fault_code if fault else 0
            data = self.codec.reply(
                position - self.offset, velocity, self.measured, s.temperature, error, s.voltage
            )
        return self.codec.reply_id, data

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        self.state, self.fault = state, fault  # told in the next reply
        return []
