"""The built-in drive, ``dbc/drive.dbc``: E2E-protected frames that carry its sample count."""

from __future__ import annotations

import can

from drive.core.encoder import quantum
from drive.core.units import TWO_PI, round_to_step
from drive.errors import AnotherSender, FrameError
from drive.protocol.codec import Codec
from drive.protocol.drivetime import SampleClock
from drive.protocol.e2e import INTERLEAVED, OK, OK_SOME_LOST, CounterCheck, E2EStatus
from drive.protocol.profile import DriveProfile, Event, Frame, Position, State, new_record
from drive.protocol.states import ControlCommand


class BuiltinProfile(DriveProfile):
    """``dbc/drive.dbc``: E2E-protected frames that carry the drive's sample count.

    Every feedback names its sample and the command applied over the sample before it,
    every command the sample it answers; the status says over which sample its torque
    was applied.  Frames that fail the CRC, the counter or the sample order raise
    :class:`FrameError` and are never used.
    """

    name = "builtin"
    direction_fix = "the drive's encoder direction; on the emulator, its mechanics.direction"

    def __init__(self, codec: Codec, encoder_bits: int, hold: int = 2) -> None:
        self.codec = codec
        # rad per unit of the position signal, by its declared unit
        unit = codec.roles.position_unit
        self.q = {"counts": quantum(encoder_bits), "revolutions": TWO_PI, "radians": 1.0}[unit]
        self.hold = hold
        self.counter = 0
        self.control_counter = 0
        self.feedback_check = CounterCheck()
        self.status_check = CounterCheck()
        self.clock = SampleClock()
        self.resolution = self.quantum = codec.torque_resolution

    @property
    def lost(self) -> int:
        return self.feedback_check.lost

    def _control(self, command: ControlCommand) -> Frame:
        data = self.codec.control.encode((command, self.control_counter))
        self.control_counter = (self.control_counter + 1) & 0xF
        return self.codec.control.frame_id, data

    def startup(self) -> list[Frame]:
        return [self._control(ControlCommand.ENABLE)]

    def commanded(self, msg: can.Message) -> float | None:
        if msg.arbitration_id != self.codec.command.frame_id:
            return None
        return self.codec.command.decode(msg.data).torque  # FrameError on a bad CRC or length

    def stops(self, msg: can.Message) -> bool:
        if msg.arbitration_id != self.codec.control.frame_id:
            return False
        return self.codec.control.decode(bytes(msg.data)).command is ControlCommand.DISABLE

    def command(self, torque: float, sample: int) -> list[Frame]:
        data = self.codec.command.encode((torque, self.counter, sample))
        self.counter = (self.counter + 1) & 0xF
        return [(self.codec.command.frame_id, data)]

    def shutdown(self) -> list[Frame]:
        last = self.clock.sample
        return [*self.command(0.0, 0 if last is None else last), self._control(ControlCommand.DISABLE)]

    def clear_fault(self) -> list[Frame]:
        return [self._control(ControlCommand.CLEAR_FAULT)]

    def receive_ids(self) -> list[int]:
        return [self.codec.feedback.frame_id, self.codec.status.frame_id]

    def send_ids(self) -> list[int]:
        return [self.codec.command.frame_id, self.codec.control.frame_id]

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        c = self.codec
        status = c.status.message
        status_rate = 1.0 / status.cycle_time if status.cycle_time else 0.0
        frames = [(8, 1.0), (8, 1.0), (status.length, status_rate)]
        if telemetry_every:
            frames += [(8, 1.0 / telemetry_every)] * len(c.telemetry.ids)
        return frames

    def handle(self, msg: can.Message) -> Event | None:
        return self.handle_data(msg.arbitration_id, msg.data)

    def handle_data(self, arb: int, frame: bytes | bytearray) -> Event | None:
        """:meth:`handle` of a frame's id and data (a log's reader has no ``can.Message``)."""
        codec = self.codec
        if arb == codec.feedback.frame_id:
            data = bytes(frame)
            position, counter, sample, age = codec.feedback.fields(data)  # the tick's: no record
            status = self.feedback_check.check(counter, data)
            if status is INTERLEAVED:
                raise self._interleaved(codec.roles.feedback, arb, self.feedback_check, counter)
            if status is not OK and status is not OK_SOME_LOST:
                raise FrameError(
                    f"{codec.roles.feedback}: {status.value} counter {counter}",
                    status is E2EStatus.REPEATED,
                )
            if self.clock.advance(sample) == 0:
                raise FrameError(
                    f"{codec.roles.feedback}: sample {sample} is not after sample {self.clock.sample}"
                )
            # the record without its Python-level __new__ (a third of a microsecond, every sample)
            return new_record(Position, (position * self.q, None, self.clock.sample, age))
        if arb == codec.status.frame_id:
            data = bytes(frame)
            st = codec.status.decode(data)
            status = self.status_check.check(st.counter, data)
            if status is E2EStatus.INTERLEAVED:
                raise self._interleaved(codec.roles.status, arb, self.status_check, st.counter)
            if not status.accepted:
                raise FrameError(
                    f"{codec.roles.status}: {status.value} counter {st.counter}", status is E2EStatus.REPEATED
                )
            sample = self.clock.near(st.sample)
            return State(st.state, st.fault, st.applied_torque, sample)
        return None

    @staticmethod
    def _interleaved(name: str, arb: int, check: CounterCheck, counter: int) -> AnotherSender:
        return AnotherSender(
            f"{name} (0x{arb:03X}): {check.describe(counter)}: two senders on the drive's stream "
            "(a forged or replayed frame)"
        )

    def quantize(self, torque: float) -> float:
        return round_to_step(torque, self.resolution)

    def check_torque_limit(self, limit: float) -> None:
        self.codec.check_torque_limit(limit)

    def message_name(self, arbitration_id: int) -> str:
        return self.codec.message_name(arbitration_id) or super().message_name(arbitration_id)
