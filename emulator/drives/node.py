"""The emulated drive on a CAN bus: state machine, command gate, watchdog, encoder, plant.

States ``Disabled``, ``Enabled`` and ``Fault`` (the DBC's ``DriveState`` table).  Time is
the drive's sample count: each feedback names its sample, and over each sample the drive
applies the newest fresh command (:class:`emulator.drives.command_gate.CommandGate`), or zero.
The watchdog counts samples too: ``watchdog_ms`` worth of samples with no fresh command
faults the drive.  Two modes, which differ only in what makes a sample pass:

- ``realtime``: the wall clock; the plant advances one sample per period whatever the
  controller does, and frames are taken in at each sample boundary;
- ``lockstep``: the controller; the plant advances when a fresh command answers the
  current sample, and, when the feedback of a sample does not reach the bus (a fault
  injected), at once with what the drive holds, since no answer can come.  A run repeats
  bit for bit, losses included.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from drive.base.timesource import SYSTEM, TimeSource
from drive.core.encoder import nearest_count, quantum
from drive.core.timeline import NO_COMMAND
from drive.errors import FrameError
from drive.protocol.codec import Codec
from drive.protocol.profile import message
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import EmulatorSettings
from emulator.drives.builtin import BuiltinSide
from emulator.drives.command_gate import CommandGate
from emulator.drives.faults import FaultInjector
from emulator.drives.measured import TorqueMeasurement
from emulator.drives.odrive import ODriveSide
from emulator.drives.side import OTHER, SYNC, TORQUE, Act, Action, DriveSide, FaultRequest
from emulator.plants import LuGrePlant, MechanicalAxis, Plant, plant_of

INT32 = (-(2**31), 2**31 - 1)
WATCH_S = 0.002  # between two looks at a watched bus, where no frame comes
ENABLED = DriveState.ENABLED  # read on every sample: as emulator.drives.side's TORQUE, SYNC, OTHER


@dataclass
class NodeStats:
    steps: int = 0
    commands: int = 0
    invalid_commands: int = 0
    stale_commands: int = 0  # refused: answering a sample too old, or one not reached
    watchdog_faults: int = 0
    watchdog_zeroed: int = 0  # samples the watchdog held at zero torque (where it zeroes)
    frames_sent: int = 0
    frames_refused: int = 0  # not sent: the bus's transmit queue was full
    max_applied_age: int = 0  # oldest command ever applied, in samples after the one it answers
    # real time: samples run more than a period after their time, and the most, ns: the host
    # held this process up, as no drive's own timer is, and the drive caught up at once
    late_samples: int = 0
    max_late_ns: int = 0


def make_side(settings: EmulatorSettings, codec: Codec) -> DriveSide:
    if settings.profile == "odrive":
        rate_ms = settings.odrive.encoder_msg_rate_ms
        every = 1 if rate_ms is None else max(1, round(rate_ms * 1e-3 * settings.rate_hz))
        return ODriveSide(settings, every)
    if settings.profile == "cia402":
        from emulator.drives.cia402 import CiA402Side

        return CiA402Side(
            settings.node_id, settings.rated_torque, settings.encoder_bits, settings.rate_hz, settings.cia402
        )
    if settings.profile == "mit":
        from emulator.drives.mit import MitSide

        return MitSide(settings.node_id, settings.mit, quantum(settings.encoder_bits))
    if settings.profile == "moteus":
        from emulator.drives.moteus import MoteusSide

        return MoteusSide(settings.node_id, quantum(settings.encoder_bits), settings.moteus)
    codec.check_torque_limit(settings.torque_limit)  # its status frame reports the applied torque
    return BuiltinSide(codec, settings.command_hold_samples, encoder_bits=settings.encoder_bits)


class DriveNode:
    def __init__(
        self,
        settings: EmulatorSettings,
        bus: can.BusABC,
        codec: Codec,
        plant: Plant | None = None,
        stop: threading.Event | None = None,
        side: DriveSide | None = None,
        clock: TimeSource = SYSTEM,
    ) -> None:
        """``codec`` is the built-in DBC's (its truth frame); ``side`` the protocol spoken,
        by default the one ``settings.profile`` names."""
        self.settings = settings
        self._watchdog = settings.watchdog_samples  # read every sample: computed once
        self.clock = clock  # its sample schedule and its frames' stamps (simulated in tests)
        self.bus = bus
        self.codec = codec
        self.side = side or make_side(settings, codec)
        self.plant = plant or plant_of(settings)
        self.plant.reset(settings.initial_position, settings.initial_velocity)
        self.stop = stop or threading.Event()
        self.state = DriveState.DISABLED
        self.fault = FaultCode.NONE
        self.applied = 0.0  # torque applied over the last sample (zero once stopped)
        self.age = NO_COMMAND  # of the command applied over the last sample
        self.gate = CommandGate(self.side.hold)
        self.fed_at = 0  # sample at which the watchdog was last fed (a fresh command)
        self.stats = NodeStats()
        self.last_refusal = ""
        self._commanded = False  # a valid command since the last SYNC (SYNC-driven profiles)
        self._delayed: deque[int] = deque(maxlen=settings.transport_delay_samples + 1)
        self.faults = FaultInjector(settings.faults, settings.dt) if settings.faults.any else None
        self.measurement = TorqueMeasurement(settings.measured_torque, settings.rated_torque, settings.dt)
        # a drive with its own timers (ODrive) says a new state in its next status, not at once
        # (but in lockstep, where its timers stand while the controller waits for that state)
        self._status_at_once = self.side.status_on_change or settings.mode == "lockstep"
        self._timed = settings.mode == "realtime"
        # its own clock, for what it watches or times (an MIT motor's silence after set zero)
        self.side.now = lambda: clock.ns() * 1e-9
        self.side.timed = settings.mode == "realtime"
        self._q = quantum(settings.encoder_bits)  # rad a count
        # in real time, the time of the current sample on the drive's clock: its frames carry it
        self._stamp: float | None = None
        self._unmeasured = False  # real time, a drive replying to each frame: a command taken, unmeasured
        # a seam for tests and tools: called with the node after each sample's plant step,
        # before its feedback (the compiled build calls no method set on an instance)
        self.on_sample: Callable[[DriveNode], None] | None = None

    @property
    def sample(self) -> int:
        return self.stats.steps

    # --- frames ------------------------------------------------------------------------

    def _send(self, arbitration_id: int, data: bytes) -> None:
        stamp = self.clock.wall() if self._stamp is None else self._stamp
        try:
            self.bus.send(message(arbitration_id, data, stamp))
        except can.CanOperationError:  # the bus's transmit queue is full (ENOBUFS): this frame is lost
            self.stats.frames_refused += 1
            return
        self.stats.frames_sent += 1

    def send_status(self, due: bool = False) -> None:
        """The state frames: all of them, or (``due``) those a side's own timers send now."""
        faults = self.faults
        applied = self.applied if faults is None else faults.reported_applied(self.applied, self.sample)
        side = self.side
        sample = -1 if side.own_timers and not due else self.sample
        for arb, data in side.status(self.state, self.fault, applied, sample):
            self._send(arb, data)

    def _changed(self) -> None:
        """The state changed, or a request asked for it: said at once, where the drive does."""
        if self._status_at_once:
            self.send_status()

    def _to_fault(self, fault: FaultCode) -> None:
        self.state = DriveState.FAULT
        self.fault = fault
        self._off()
        self._changed()

    def _off(self) -> None:
        """No torque from now on: the bridge is off, so is the current it measures."""
        self.applied = 0.0
        self.gate.reset()
        self.measurement.reset()
        self.side.measured = 0.0

    def _counts(self) -> int:
        return nearest_count(self.plant.position, self._q)

    def send_feedback(self) -> bool:
        """The feedback of the current sample; whether it went on the bus (faults may drop it)."""
        steps = self.stats.steps
        counts = self._counts()
        faults = self.faults
        if faults is not None:
            counts += faults.position_offset(steps)
        if not INT32[0] <= counts <= INT32[1]:
            if self.state != DriveState.FAULT:
                self._to_fault(FaultCode.POSITION_OVERFLOW)
            counts = max(INT32[0], min(INT32[1], counts))
        self._delayed.append(counts)
        out = self.side.feedback(self._delayed[0], self.plant.velocity, self.applied, steps, self.age)
        if out is None:
            return False
        arb, data = out
        if faults is None:
            self._send(arb, data)
            delivered = True
        else:
            frames = faults.feedback(data, steps)
            for frame in frames:
                self._send(arb, frame)
            delivered = any(frame is data for frame in frames)
        if self.settings.truth and steps % self.settings.status_every == 0:
            bristle = self.plant.bristle if isinstance(self.plant, (LuGrePlant, MechanicalAxis)) else 0.0
            self._send(self.codec.truth.frame_id, self.codec.truth.encode((self.plant.velocity, bristle)))
        return delivered

    def _answer(self) -> None:
        for arb, data in self.side.outbox():
            self._send(arb, data)

    def handle(self, msg: can.Message) -> bool:
        """Take in one frame; True if it is a fresh command answering the current sample."""
        # a 29-bit frame is someone else's, but where the protocol's own ids are (moteus)
        if msg.is_error_frame or (msg.is_extended_id and not self.side.extended):
            return False
        side = self.side
        if msg.is_remote_frame:  # a request for a frame the drive sends (ODrive's Get_*)
            for arb, data in side.remote(msg.arbitration_id, self._counts(), self.plant.velocity):
                self._send(arb, data)
            return False
        try:
            action = side.action(msg, self.stats.steps)
        except FrameError as exc:  # a FaultRequest faults an enabled drive too
            self._answer()
            self.stats.invalid_commands += 1
            self.last_refusal = str(exc)
            if isinstance(exc, FaultRequest) and self.state == DriveState.ENABLED:
                self._to_fault(exc.fault)
            if side.command_clocked and side.owed:
                self._clocked(Action(OTHER))
            return False
        self._answer()
        if action is None:
            return False
        if side.any_frame_feeds_watchdog:
            self.fed_at = self.stats.steps
        if side.command_clocked:
            self._clocked(action)
            return False
        what, value, answered = action.what, action.torque, action.answers
        if what is SYNC:
            # one sample: in lockstep the plant moves only under a command taken since the
            # last SYNC; in real time at each SYNC, under what the drive holds
            if self.state == ENABLED and (self._commanded or self._timed):
                self._commanded = False
                self.advance()
            else:
                self.send_feedback()
            return False
        if what is TORQUE:
            self._commanded = self._command(value, self.sample if answered is None else answered)
            return self._commanded and not self.side.sync_driven
        if what is not OTHER:
            self._control(what)
        return False

    def _clocked(self, action: Action) -> None:
        """A frame to a drive that replies to each (MIT mode, moteus): in lockstep it ends
        the sample, under the torque held; then what it asks is done (a moteus enabled by a
        position command takes its torque too), and the reply owed goes out, of the sample
        that ended (real time: at once)."""
        if self.settings.mode == "lockstep":
            if self.state == ENABLED:
                self.advance(feedback=False)
        elif self._unmeasured:
            self._measure_held()
        what = action.what
        if what is TORQUE:
            self._unmeasured = self._command(action.torque, self.sample) or self._unmeasured
        elif what is not OTHER:
            self._control(what)
            if what is Act.ENABLE and self.state == ENABLED and action.torque:
                self._command(action.torque, self.sample)
        if self.side.owed:
            self.send_feedback()

    def _measure_held(self) -> None:
        """Real time: the current a command taken since the last sample drives, as the
        reply to the next frame measures it.  The firmware's current loop runs some 40 times
        a sample, so a reply reports the command before it however soon after it came, and
        a burst of frames this process was late to take is answered as the drive would have
        answered them, apart on the wire."""
        self._unmeasured = False
        torque = self.gate.select(self.stats.steps)[0] if self.state == ENABLED else 0.0
        self.side.measured = self.measurement.step(torque, self.plant.position)

    def _command(self, torque: float, answered: int) -> bool:
        stats = self.stats
        stats.commands += 1
        if self.state != ENABLED:
            return False
        limit = self.settings.torque_limit
        now = stats.steps
        why = self.gate.offer(answered, min(limit, max(-limit, torque)), now)
        if why is not None:
            stats.stale_commands += 1
            self.last_refusal = why
            return False
        self.fed_at = now
        return answered == now

    def _disable(self) -> None:
        self.state = DriveState.DISABLED
        self._off()
        self._changed()

    def _control(self, command: Act) -> None:
        if command is Act.ENABLE and self.state == DriveState.DISABLED:
            self.state = DriveState.ENABLED
            self.fed_at = self.sample
            self.gate.reset()
            self.side.new_session()
            self.age = NO_COMMAND
            self._changed()
            if self.settings.mode == "lockstep" and not self.side.sync_driven:
                self.send_feedback()  # the first sample, which the first command answers
        elif command is Act.DISABLE and self.state == DriveState.ENABLED:
            self._disable()
        elif command is Act.CLEAR_FAULT and self.state == DriveState.FAULT:
            self.state = DriveState.DISABLED
            self.fault = FaultCode.NONE
            self.side.new_session()
            self._changed()
        elif command is Act.ESTOP:
            self._to_fault(FaultCode.EMERGENCY_STOP)
        else:  # a request the state does not take (Enable in fault, say): answered with the state
            self._changed()

    def advance(self, feedback: bool = True) -> bool:
        """One sample of the plant with what the gate selects, then its feedback (where
        ``feedback``: a drive that replies to each frame replies once it took the frame);
        whether that feedback reached the bus."""
        s = self.stats.steps
        side = self.side
        torque, age = 0.0, NO_COMMAND
        if self.state == ENABLED:
            if s - self.fed_at >= self._watchdog:
                if side.watchdog_zeroes:  # the command zeroed, the drive enabled still, nothing said
                    self.stats.watchdog_zeroed += 1
                else:
                    self.stats.watchdog_faults += 1
                    self._to_fault(FaultCode.WATCHDOG)
            else:
                torque, age = self.gate.select(s)
                if age != NO_COMMAND and age > self.stats.max_applied_age:
                    self.stats.max_applied_age = age
                if self.faults is not None:
                    torque += self.faults.foreign(s)
                if side.limits:  # the drive's own limits on the torque (ODrive's vel_limit)
                    torque = side.limited(torque, self.plant.velocity, self.plant.position)
                    if side.overspeed:
                        self._to_fault(FaultCode.OVERSPEED)
                        torque = 0.0
        elif (  # 0.5.6 checks it in IDLE too
            side.watchdog_always and self.state == DriveState.DISABLED and s - self.fed_at >= self._watchdog
        ):
            self.stats.watchdog_faults += 1
            self._to_fault(FaultCode.WATCHDOG)
        self.plant.step(torque, self.settings.dt)
        self.applied, self.age = torque, age
        side.measured = self.measurement.step(torque, self.plant.position)
        self._unmeasured = False
        self.stats.steps += 1
        if self.on_sample is not None:
            self.on_sample(self)
        faults = self.faults
        if faults is not None and self.state == ENABLED:
            if faults.drive_fault(self.stats.steps):
                self._to_fault(FaultCode.INJECTED)
            elif faults.drive_disables(self.stats.steps):
                self._disable()
        delivered = self.send_feedback() if feedback else True
        if side.own_timers:
            self.send_status(due=True)
        elif self.stats.steps % self.settings.status_every == 0:
            self.send_status()
        return delivered

    # --- modes -------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        limit = self.limit
        if self.lockstep:
            self._run_lockstep(limit)
        else:
            self._run_realtime(limit)
        return self.report()

    @property
    def lockstep(self) -> bool:
        """Whether frames pace the plant (lockstep, or SYNC: the clock of a CiA 402 drive)."""
        return self.settings.mode == "lockstep" or self.side.sync_driven

    @property
    def limit(self) -> int | None:
        """The samples the settings' duration allows (``None``: no end)."""
        s = self.settings
        return None if s.duration_s is None else round(s.duration_s * s.rate_hz)

    def report(self) -> dict[str, Any]:
        """The node's counters and state, as ``emulator run`` prints them at the end."""
        return {
            "steps": self.stats.steps,
            "commands": self.stats.commands,
            "invalid_commands": self.stats.invalid_commands,
            "stale_commands": self.stats.stale_commands,
            "watchdog_faults": self.stats.watchdog_faults,
            "watchdog_zeroed": self.stats.watchdog_zeroed,
            "max_applied_age": self.stats.max_applied_age,
            "late_samples": self.stats.late_samples,
            "max_late_ms": round(self.stats.max_late_ns * 1e-6, 3),
            "frames_refused": self.stats.frames_refused,
            "last_refusal": self.last_refusal or None,
            "state": self.state,
            "fault": self.fault,
        }

    def _done(self, limit: int | None) -> bool:
        return self.stop.is_set() or (limit is not None and self.stats.steps >= limit)

    def _run_lockstep(self, limit: int | None) -> None:
        # a drive that watches its bus by its own clock (CiA 402's heartbeat consumer and
        # SYNC period), run in real time, looks between frames too
        watching = self.side.watches and self.settings.mode == "realtime"
        wait = WATCH_S if watching else 0.05
        while not self._done(limit):
            msg = self.bus.recv(wait)
            if msg is not None:
                self.take(msg, limit)
            if watching and self.state == ENABLED and (fault := self.side.watch()) is not None:
                self._to_fault(fault)

    def take(self, msg: can.Message, limit: int | None = None) -> None:
        """Lockstep: take one frame; a fresh command for the current sample advances the
        plant, and a sample whose feedback is lost advances it again at once, with what the
        drive holds, since no answer can come (taking in what the controller sends
        meanwhile: a stop)."""
        if not self.handle(msg):
            return
        delivered = self.advance()
        while not delivered and self.state == ENABLED and not self._done(limit):
            while (pending := self.bus.recv(0.0)) is not None:
                self.handle(pending)
            if self.state != ENABLED:
                break
            delivered = self.advance()

    def _run_realtime(self, limit: int | None) -> None:
        """A sample every period of the drive's clock, which is exact: a frame is stamped
        with its sample's time on it, as a hardware drive's regular schedule and a kernel's
        receive timestamp show it (where the bus keeps the stamp: the emulator's virtual
        bus), not with this process's lateness (a Python program on a shared host, which a
        drive on its own timer does not have); a drive that replies to each frame replies
        at once, so its reply is stamped with the time the frame it answers came (at the
        bus's end: the server's stamp), as late as this process took it or not."""
        period = round(1e9 * self.settings.dt)
        clock = self.clock
        start = clock.ns()
        wall = clock.wall()
        k = 0
        clocked = self.side.command_clocked
        while not self._done(limit):
            k += 1
            if clocked:  # a drive that replies to each frame takes it as it comes
                while (left := start + k * period - clock.ns()) > 0:
                    msg = self.bus.recv(left * 1e-9)
                    if msg is not None:
                        self._stamp = msg.timestamp
                        self.handle(msg)
            at = self._stamp = wall + k * period * 1e-9
            late = clock.sleep_until(start + k * period) - (start + k * period)
            if late > period:
                self.stats.late_samples += 1
                if late > self.stats.max_late_ns:
                    self.stats.max_late_ns = late
            while (msg := self.bus.recv(0.0)) is not None:
                if clocked:  # its reply is on the wire as soon as the frame came, as a drive's is
                    self._stamp = msg.timestamp
                self.handle(msg)
            self._stamp = at
            self.advance()
