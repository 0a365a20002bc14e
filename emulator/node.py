"""The emulated drive on a CAN bus: state machine, command watchdog, encoder, plant.

States ``Disabled``, ``Enabled`` and ``Fault`` (the DBC's ``DriveState`` table).  Torque is
applied only while enabled; no valid command within ``watchdog_ms`` faults the drive and
zeroes the torque.  Two modes:

- ``realtime``: the plant advances one sample per period of the wall clock, and the drive
  sends its encoder feedback every sample, whatever the controller does;
- ``lockstep``: the plant advances one sample per valid command, and the feedback of the
  new sample answers it, so a run is as fast as the two processes allow and repeats bit
  for bit.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import can

from drive.core.encoder import position_to_counts
from drive.errors import FrameError
from drive.protocol.codec import Codec
from drive.runtime.timing import sleep_until
from emulator.faults import FaultInjector
from emulator.plants import LuGrePlant, Plant, make_plant
from emulator.protocols import BuiltinSide, CiA402Side, DriveSide, ODriveSide
from emulator.settings import EmulatorSettings

INT32 = (-(2**31), 2**31 - 1)


@dataclass
class NodeStats:
    steps: int = 0
    commands: int = 0
    invalid_commands: int = 0
    watchdog_faults: int = 0
    frames_sent: int = 0


def make_side(settings: EmulatorSettings, codec: Codec) -> DriveSide:
    if settings.profile == "odrive":
        return ODriveSide(settings.node_id, settings.encoder_bits)
    if settings.profile == "cia402":
        return CiA402Side(settings.node_id, settings.rated_torque)
    codec.check_torque_limit(settings.torque_limit)  # its status frame reports the applied torque
    return BuiltinSide(codec)


class DriveNode:
    def __init__(
        self,
        settings: EmulatorSettings,
        bus: can.BusABC,
        codec: Codec,
        plant: Plant | None = None,
        stop: threading.Event | None = None,
        side: DriveSide | None = None,
    ) -> None:
        """``codec`` is the built-in DBC's (its truth frame); ``side`` the protocol spoken,
        by default the one ``settings.profile`` names."""
        self.settings = settings
        self.bus = bus
        self.codec = codec
        self.side = side or make_side(settings, codec)
        self.plant = plant or make_plant(settings.plant)
        self.plant.reset(settings.initial_position, settings.initial_velocity)
        self.stop = stop or threading.Event()
        self.state = "Disabled"
        self.fault = "None"
        self.applied = 0.0
        self.stats = NodeStats()
        self._commanded = False  # a valid command since the last SYNC (SYNC-driven profiles)
        self._delayed: deque[int] = deque(maxlen=settings.transport_delay_samples + 1)
        self._last_command_ns: int | None = None
        self._watchdog_ns = round(settings.watchdog_ms * 1e6)
        self.faults = FaultInjector(settings.faults, settings.dt) if settings.faults.any else None

    # --- frames ------------------------------------------------------------------------

    def _send(self, arbitration_id: int, data: bytes) -> None:
        self.bus.send(
            can.Message(timestamp=time.time(), arbitration_id=arbitration_id, data=data, is_extended_id=False)
        )
        self.stats.frames_sent += 1

    def send_status(self) -> None:
        for arb, data in self.side.status(self.state, self.fault, self.applied):
            self._send(arb, data)

    def _to_fault(self, fault: str) -> None:
        self.state = "Fault"
        self.fault = fault
        self.applied = 0.0
        self.send_status()

    def send_feedback(self) -> None:
        counts = position_to_counts(self.plant.position, self.settings.encoder_bits)
        faults = self.faults
        if faults is not None:
            counts += faults.position_offset(self.stats.steps)
        if not INT32[0] <= counts <= INT32[1]:
            if self.state != "Fault":
                self._to_fault("PositionOverflow")
            counts = max(INT32[0], min(INT32[1], counts))
        self._delayed.append(counts)
        arb, data = self.side.feedback(self._delayed[0], self.plant.velocity, self.applied)
        for frame in [data] if faults is None else faults.feedback(data, self.stats.steps):
            self._send(arb, frame)
        if self.settings.truth and self.stats.steps % self.settings.status_every == 0:
            bristle = self.plant.bristle if isinstance(self.plant, LuGrePlant) else 0.0
            self._send(self.codec.truth_id, self.codec.encode_truth(self.plant.velocity, bristle))

    def handle(self, msg: can.Message) -> bool:
        """Take in one frame; True if it is a valid torque command taken while enabled."""
        if msg.is_error_frame or msg.is_remote_frame:
            return False
        try:
            action = self.side.action(msg)
        except FrameError:
            self.stats.invalid_commands += 1
            return False
        if action is None:
            return False
        what, value = action
        if self.side.any_frame_feeds_watchdog:
            self._last_command_ns = time.perf_counter_ns()
        if what == "sync":
            # one sample: the plant moves only under a command taken since the last SYNC
            if self.state == "Enabled" and self._commanded:
                self._commanded = False
                self.advance()
            else:
                self.send_feedback()
            return False
        if what == "torque":
            self._commanded = self._command(value)
            return self._commanded and not self.side.sync_driven
        if what != "other":
            self._control(what)
        return False

    def _command(self, torque: float) -> bool:
        self.stats.commands += 1
        if self.state != "Enabled":
            return False
        limit = self.settings.torque_limit
        self.applied = min(limit, max(-limit, torque))
        self._last_command_ns = time.perf_counter_ns()
        return True

    def _control(self, command: str) -> None:
        if command == "Enable" and self.state == "Disabled":
            self.state = "Enabled"
            self._last_command_ns = time.perf_counter_ns()
            self.send_status()
            if self.settings.mode == "lockstep" and not self.side.sync_driven:
                self.send_feedback()  # the first sample, which the first command answers
        elif command == "Disable" and self.state == "Enabled":
            self.state = "Disabled"
            self.applied = 0.0
            self.send_status()
        elif command == "ClearFault" and self.state == "Fault":
            self.state = "Disabled"
            self.fault = "None"
            self.send_status()
        elif command == "EmergencyStop":
            self._to_fault("EmergencyStop")

    def _watchdog(self) -> None:
        last = self._last_command_ns
        if self.state == "Enabled" and last is not None and time.perf_counter_ns() - last > self._watchdog_ns:
            self.stats.watchdog_faults += 1
            self._to_fault("Watchdog")

    def advance(self) -> None:
        """One sample of the plant with the applied torque, then its feedback."""
        self.plant.step(self.applied, self.settings.dt)
        self.stats.steps += 1
        faults = self.faults
        if faults is not None and self.state == "Enabled" and faults.drive_fault(self.stats.steps):
            self._to_fault("Injected")
        self.send_feedback()
        if self.stats.steps % self.settings.status_every == 0:
            self.send_status()

    # --- modes -------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        s = self.settings
        limit = None if s.duration_s is None else round(s.duration_s * s.rate_hz)
        if s.mode == "lockstep" or self.side.sync_driven:  # SYNC is the clock of a CiA 402 drive
            self._run_lockstep(limit)
        else:
            self._run_realtime(limit)
        return {
            "steps": self.stats.steps,
            "commands": self.stats.commands,
            "invalid_commands": self.stats.invalid_commands,
            "watchdog_faults": self.stats.watchdog_faults,
            "state": self.state,
            "fault": self.fault,
        }

    def _run_lockstep(self, limit: int | None) -> None:
        while not self.stop.is_set() and (limit is None or self.stats.steps < limit):
            msg = self.bus.recv(0.05)
            if msg is not None and self.handle(msg):
                self.advance()
            self._watchdog()

    def _run_realtime(self, limit: int | None) -> None:
        period = round(1e9 * self.settings.dt)
        start = time.perf_counter_ns()
        k = 0
        while not self.stop.is_set() and (limit is None or k < limit):
            k += 1
            sleep_until(start + k * period)
            while (msg := self.bus.recv(0.0)) is not None:
                self.handle(msg)
            self._watchdog()
            self.advance()
