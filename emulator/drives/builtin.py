"""The built-in drive's side of ``dbc/drive.dbc``: E2E-checked commands in, its sample out."""

from __future__ import annotations

import can

from drive.core.encoder import quantum
from drive.core.timeline import NO_COMMAND
from drive.core.units import TWO_PI
from drive.errors import FrameError
from drive.protocol.codec import Codec
from drive.protocol.drivetime import nearest
from drive.protocol.e2e import (
    INTERLEAVED,
    OK,
    OK_SOME_LOST,
    REPEATED,
    WRONG_SEQUENCE,
    CounterCheck,
    E2EStatus,
    E2EWindow,
)
from drive.protocol.profile import Frame
from drive.protocol.states import DriveState, FaultCode
from emulator.drives.side import REQUESTS, TORQUE, Action, DriveSide, FaultRequest, new_record


class BuiltinSide(DriveSide):
    """``dbc/drive.dbc``: E2E checks on commands and control requests, sample time out.

    On the command stream a wrong sequence (two counters interleaved, or the same counter
    with other content) is a second sender and faults the drive at once; CRC failures go to
    the E2E window, and an invalid window faults it too.
    """

    def __init__(
        self, codec: Codec, hold: int = 2, window: int = 16, max_errors: int = 4, encoder_bits: int = 16
    ) -> None:
        self.codec = codec
        self.hold = hold
        # the position signal in its declared unit, as the controller's profile reads it
        unit = codec.roles.position_unit
        self.scale = (
            None if unit == "counts" else quantum(encoder_bits) / (TWO_PI if unit == "revolutions" else 1.0)
        )
        self.commands = CounterCheck()
        self.command_window = E2EWindow(window, max_errors)
        self.counter = 0
        self.status_counter = 0

    def outbox(self) -> list[Frame]:
        """Frames the drive sends in answer to the frame it just took (SDO, heartbeat)."""
        return []

    def new_session(self) -> None:
        self.commands.reset()
        self.command_window.reset()

    def _refuse(self, what: str, status: E2EStatus) -> None:
        if not self.command_window.record(status):
            raise FaultRequest(f"{what}: the command stream lost its integrity", FaultCode.COMMAND_INTEGRITY)

    def action(self, msg: can.Message, sample: int) -> Action | None:
        codec = self.codec
        arb = msg.arbitration_id
        if arb == codec.command.frame_id:
            name = codec.roles.command
            data = bytes(msg.data)
            try:
                torque, counter, raw_sample = codec.command.fields(data)  # every sample's: no record
            except FrameError as exc:
                self._refuse(str(exc), E2EStatus.ERROR)
                raise
            status = self.commands.check(counter, data)
            if status is INTERLEAVED:  # the rule the controller applies to our streams
                raise FaultRequest(f"{name}: {self.commands.describe(counter)}", FaultCode.SECOND_SENDER)
            if status is WRONG_SEQUENCE:
                self._refuse(f"{name}: wrong sequence, counter {counter}", status)
            if status is not OK and status is not OK_SOME_LOST:  # not accepted
                repeated = status is REPEATED
                raise FrameError(f"{name}: {status.value} counter {counter}", repeated)
            self.command_window.record(status)
            answered = nearest(sample, raw_sample)  # the controller's own unwrapping
            return new_record(Action, (TORQUE, torque, answered))
        if arb == codec.control.frame_id:
            # requests are events and idempotent (Enable twice is Enable): the CRC is checked,
            # the counter not judged, since each controller session starts its own
            return Action(REQUESTS[codec.control.decode(msg.data).command], 0.0, None)
        return None

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame:
        position = counts if self.scale is None else counts * self.scale
        data = self.codec.feedback.encode((position, self.counter, sample, min(age, NO_COMMAND)))
        self.counter = (self.counter + 1) & 0xF
        return self.codec.feedback.frame_id, data

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        data = self.codec.status.encode((state, fault, applied, sample, self.status_counter))
        self.status_counter = (self.status_counter + 1) & 0xF
        return [(self.codec.status.frame_id, data)]
