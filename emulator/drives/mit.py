"""The emulated MIT-mode motor: a reply to every frame on its id, written from the
protocol as its vendors publish it (``dbc/mit.dbc``, :mod:`drive.protocol.profiles.mit`).

Enter motor mode enables it, exit disables it, set zero makes the position where it
stands the zero (a motor that leaves motor mode by itself tells it by its error code, as
in fault); any other frame is a command, applied as its feedforward torque (kp and
kd must be 0: the emulated motor plays the torque loop only).  Each frame owes one reply
of the position, velocity and torque at that moment (lockstep: the frame ends the
sample, under the torque held), with the temperature and an error code where the reply
has 8 bytes; in fault the error code is ``fault_code``, and a 6-byte reply cannot tell it.
"""

from __future__ import annotations

import can

from drive.errors import FrameError
from drive.protocol.profile import Frame
from drive.protocol.profiles.mit import ENTER, EXIT, SPECIAL, ZERO, MitCodec
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import MitMotor
from emulator.drives.side import Act, Action, DriveSide

REQUESTS = {ENTER: Act.ENABLE, EXIT: Act.DISABLE, ZERO: Act.OTHER}


class MitSide(DriveSide):
    command_clocked = True
    hold: int | None = None  # the motor holds its last command (until the watchdog)

    def __init__(self, node_id: int, settings: MitMotor, q: float) -> None:
        """``q``: rad a count of the emulated encoder, under the reply's own code."""
        self.codec = MitCodec(node_id, settings.ranges(), settings.reply_id)
        self.settings = settings
        self.q = q
        self.owed = False  # a frame taken and not replied to yet
        self.offset = 0.0  # rad: the zero set
        self._zero = False  # set zero asked, done at the reply (where the motor stands)
        self.state = DriveState.DISABLED
        self.entered = False  # in motor mode by the controller's request (else it left by itself)
        self.gains_refused = 0

    def action(self, msg: can.Message, sample: int) -> Action | None:
        if msg.arbitration_id != self.codec.motor_id:
            return None
        self.owed = True  # even a frame refused is answered: the firmware replies to each
        codes = self.codec.command_fields(msg.data)
        if codes[:4] == (0xFFFF, 0xFFF, 0xFFF, 0xFFF) and codes[4] in SPECIAL:
            self._zero = codes[4] == ZERO
            if codes[4] != ZERO:
                self.entered = codes[4] == ENTER
            return Action(REQUESTS[codes[4]], 0.0, None)
        _, _, kp, kd, torque = self.codec.decode_command(codes)
        if codes[2] or codes[3]:
            self.gains_refused += 1
            raise FrameError(
                f"MIT_Command kp {kp:g}, kd {kd:g}: the emulated motor plays torque through t_ff "
                "alone (kp = kd = 0)"
            )
        return Action(Act.TORQUE, torque, None)

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        if not self.owed:
            return None
        self.owed = False
        position = counts * self.q
        if self._zero:
            self._zero = False
            self.offset = position
        s = self.settings
        # in fault, or out of motor mode by itself: the only way its reply can say so
        fault = self.state == DriveState.FAULT or (self.entered and self.state == DriveState.DISABLED)
        data = self.codec.reply(
            position - self.offset,
            velocity,
            self.measured,  # the reply's torque: measured from the phase currents
            s.reply_length,
            s.temperature,
            s.fault_code if fault else 0,
        )
        return self.codec.reply_id, data

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        self.state = state  # told in the next reply's error code
        return []
