"""The emulated CiA 402 drive: a python-canopen ``LocalNode`` built from an EDS, started
the way a real drive is.

It answers SDOs from its object dictionary, whose PDO mapping is the EDS's factory
default until a master writes another one; it takes PDOs only once NMT has started it,
and reads its RPDO1 and writes its TPDO1 by the mapping in its dictionary at that moment
(python-canopen's ``PdoMap``).  SYNC is its clock: one SYNC, one sample, one TPDO1 (if
synchronous), and a heartbeat every 0x1017 ms of those samples.  The device-control
state machine is :mod:`drive.protocol.profiles.cia402`'s tables.  Quirks of real drives, for
tests (``cia402`` in the emulator settings): start in FAULT, a statusword that lags the
state by some SYNCs, a drive that takes 0x6060 = 10 but stays in its old mode, or
shows it some milliseconds late.

As real drives do: it sends EMCY on each fault (and code 0 on its reset); it clips the
target torque at 0x6072, clearing statusword bit 12 meanwhile; it drops a synchronous RPDO
that comes later after the SYNC than the window 0x1007; and, run in real time, it watches
the controller's heartbeat by its consumer 0x1016 and the SYNC by its period 0x1006, and
faults (EMCY 0x8130, 0x8100) in operation enabled when either falls silent.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any, cast

import can

from drive.core.units import TWO_PI
from drive.errors import FrameError
from drive.protocol.profile import Frame
from drive.protocol.profiles import cia402 as p
from drive.protocol.profiles.cia402 import CiA402State as S
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import CiA402Quirks
from emulator.drives.side import Act, Action, DriveSide


class _Outbox:
    """The bus python-canopen's network sends through: frames queue for the node to send."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append((msg.arbitration_id, bytes(msg.data)))


# the EMCY each of the emulator's faults raises (CiA 301, 402 codes), with its error register
EMCY = {
    FaultCode.WATCHDOG: (0x8250, 0x11),  # RPDO timeout; generic, communication
    FaultCode.HEARTBEAT_LOST: (0x8130, 0x11),
    FaultCode.SYNC_LOST: (0x8100, 0x11),
    FaultCode.POSITION_OVERFLOW: (0x7300, 0x01),
    FaultCode.OVERSPEED: (0x8400, 0x01),
    FaultCode.COMMAND_INTEGRITY: (0x8200, 0x11),
    FaultCode.SECOND_SENDER: (0x8200, 0x11),
}
GENERIC = (0x1000, 0x01)
EVENT_DRIVEN = 254  # transmission types 254 and 255: a TPDO goes out on a change
QUICK_STOP_OPTION = 0x605A  # 0 to 4: then switch on disabled; 5 to 8: stay in quick stop active


class CiA402Side(DriveSide):
    sync_driven = True
    watches = True

    def __init__(
        self,
        node_id: int,
        rated_torque: float,
        encoder_bits: int = 16,
        rate_hz: float = 1000.0,
        quirks: CiA402Quirks | None = None,
    ) -> None:
        canopen = p.import_canopen()
        self.quirks = quirks or CiA402Quirks()
        self.db = p.CiA402Database(node_id)
        self.step = p.torque_step(rated_torque)
        self.rate_hz = rate_hz
        self.counts_per_revolution = p.counts_per_revolution(encoder_bits)
        eds = Path(self.quirks.eds) if self.quirks.eds else p.CIA402_EDS
        self.node = cast(Any, canopen.LocalNode(node_id, str(eds)))  # python-canopen is partly typed
        # its heartbeat counts SYNCs (drive time) here, not python-canopen's wall-clock task
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self._bus = _Outbox()
        network: Any = canopen.Network()
        network.bus = self._bus
        network.add_node(self.node)
        self.network = network
        self.node.nmt.state = "PRE-OPERATIONAL"  # after boot-up
        data: Any = self.node.sdo
        data[p.RATED_TORQUE].raw = round(rated_torque * 1000)  # mN m
        if p.ENCODER_RESOLUTION in self.node.object_dictionary:
            data[p.ENCODER_RESOLUTION][1].raw = self.counts_per_revolution
            data[p.ENCODER_RESOLUTION][2].raw = 1
        self.heartbeat_ms = int(data[p.HEARTBEAT_TIME].raw)  # 0x1017, kept as it is written
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._write)
        self.state = S.FAULT if self.quirks.start_in_fault else S.SWITCH_ON_DISABLED
        self.controlword = 0
        self.mode = 0  # 0x6061, the mode in use
        self.values: dict[int, int] = {}  # the drive's live objects, by index
        self.operational = False
        self.rpdo: Any = None  # the PDO maps, read from the dictionary at NMT start
        self.tpdo: Any = None
        self._syncs = 0
        self._last_tpdo = b""
        self._shown: deque[int] = deque(maxlen=self.quirks.statusword_lag + 1)
        self.now = time.monotonic  # s; the node sets its own clock's
        self._mode_asked = (0, 0.0)  # the mode 0x6060 asked for, and when
        self.clipping = False  # the target beyond 0x6072 in the last RPDO
        self._last_sync: float | None = None  # when the last SYNC came, since NMT start
        # its receive stamp, which the window is counted from, as a drive's CAN controller
        # stamps a frame on receipt: not this process's time to handle it (0: unstamped)
        self._sync_stamp = 0.0
        self._last_master: float | None = None  # when the controller's heartbeat last came
        self.late_rpdos = 0  # dropped: after the sync window 0x1007
        self.timed = False  # run in real time: the window is timed (lockstep has no time)
        self._event_sent = 0.0  # when an event-driven TPDO1 last went out

    # --- the object dictionary -----------------------------------------------------------

    def statusword(self) -> int:
        word = p.STATUSWORD[self.state] | 0x0200  # bit 9: remote, the controlword is obeyed
        if self.state == S.OPERATION_ENABLED and self.mode == p.CST and not self.clipping:
            word |= p.FOLLOWS_TARGET
        return word

    def _object(self, index: int, subindex: int = 0) -> int:
        """An object's value as the dictionary holds it now (written, else the EDS default)."""
        data: Any = self.node.sdo
        entry = data[index] if not subindex else data[index][subindex]
        return int(entry.raw)

    def _has(self, index: int) -> bool:
        return index in self.node.object_dictionary

    def _read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == p.STATUSWORD_OBJECT:
            return self.statusword()
        if index == p.MODES_DISPLAY:
            self._settle_mode()
            return self.mode
        if index == p.SUPPORTED_MODES and self.quirks.refuse_cst:
            return int(od.default) & ~p.CST_SUPPORTED
        return self.values.get(index)

    def _write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == p.MODES_OF_OPERATION:
            mode = int(od.decode_raw(data))
            self._mode_asked = (mode, self.now())
            if not self.quirks.mode_switch_ms:
                self._set_mode(mode)
        elif index == p.HEARTBEAT_TIME:
            self.heartbeat_ms = int(od.decode_raw(data))

    def _settle_mode(self) -> None:
        """The mode 0x6060 asked for, once the drive took its time to switch to it."""
        asked, at = self._mode_asked
        if asked != self.mode and self.now() - at >= self.quirks.mode_switch_ms * 1e-3:
            self._set_mode(asked)

    def _set_mode(self, mode: int) -> None:
        if mode == p.CST and self.quirks.refuse_cst:
            return
        self.mode = mode

    # --- frames ------------------------------------------------------------------------

    def outbox(self) -> list[Frame]:
        if self.quirks.mode_switch_ms:
            self._settle_mode()
        tpdo = self.tpdo
        if self.operational and tpdo is not None and tpdo.enabled and tpdo.trans_type >= EVENT_DRIVEN:
            self._event_tpdo()  # an event-driven TPDO1 goes out as its objects change
        out, self._bus.frames = self._bus.frames, []
        return out

    def _event_tpdo(self) -> None:
        self.values[p.STATUSWORD_OBJECT] = self.statusword()
        self.values[p.MODES_DISPLAY] = self.mode
        for var in self.tpdo.map:
            var.raw = self.values.get(var.index, 0)
        data = bytes(self.tpdo.data)
        now = self.now()
        timer = self.tpdo.event_timer or 0  # ms: sent then too, changed or not (CiA 301)
        if data != self._last_tpdo or (timer and now - self._event_sent >= timer * 1e-3):
            self._last_tpdo = data
            self._event_sent = now
            self._bus.frames.append((self.tpdo.cob_id, data))

    def _nmt_changed(self) -> Action:
        operational = self.node.nmt.state == "OPERATIONAL"
        if operational and not self.operational:
            self.rpdo, self.tpdo = self.node.rpdo[1], self.node.tpdo[1]
            self.rpdo.read()
            self.tpdo.read()
            self._last_tpdo = b""
        was_enabled = self.state == S.OPERATION_ENABLED
        self.operational = operational
        if not operational and was_enabled:  # PDOs stop: the drive disables itself
            self.state = S.SWITCH_ON_DISABLED
            return Action(Act.DISABLE, 0.0, None)
        return Action(Act.OTHER, 0.0, None)

    def _after_sync(self, msg: can.Message) -> float:
        """Seconds from the last SYNC's arrival to ``msg``'s: by their receive stamps where
        both have one, else by when this drive handled each."""
        assert self._last_sync is not None
        if msg.timestamp and self._sync_stamp:
            return float(msg.timestamp - self._sync_stamp)
        return self.now() - self._last_sync

    def action(self, msg: can.Message, sample: int) -> Action | None:
        arb = msg.arbitration_id
        name = self.db.names.get(arb)
        if arb == self.node.sdo.rx_cobid or name == "NMT":
            self.network.notify(arb, bytes(msg.data), msg.timestamp)
            return self._nmt_changed() if name == "NMT" else Action(Act.OTHER, 0.0, None)
        if name == "SYNC":
            self._heartbeat()
            if self.operational:
                self._last_sync = self.now()
                self._sync_stamp = msg.timestamp
            return Action(Act.SYNC, 0.0, None) if self.operational else None
        if name == "MasterHeartbeat" or arb == self._consumed_id():
            self._last_master = self.now()
            return None
        if name != "RPDO1" or not self.operational or not self.rpdo.enabled:
            return None
        window = self._object(p.SYNC_WINDOW) if self.timed and self._has(p.SYNC_WINDOW) else 0
        if window and self._last_sync is not None and self._after_sync(msg) > window * 1e-6:
            self.late_rpdos += 1  # CiA 301: a synchronous RPDO after the window is not taken
            return None
        needed = (self.rpdo.length + 7) // 8
        if len(msg.data) < needed:  # a real drive raises EMCY 0x8210 and ignores it
            raise FrameError(f"RPDO1: {len(msg.data)} bytes, its mapping needs {needed}")
        self.rpdo.data = bytearray(msg.data[:needed])
        for var in self.rpdo.map:
            self.values[var.index] = int(var.raw)
        previous, self.controlword = self.controlword, self.values.get(p.CONTROLWORD, 0)
        if p.MODES_OF_OPERATION in self.values:
            self._set_mode(self.values[p.MODES_OF_OPERATION])
        before = self.state
        after = p.TRANSITIONS.get((before, p.command_of(self.controlword, previous)), before)
        if after == S.QUICK_STOP_ACTIVE and self._quick_stop_ends():
            after = S.SWITCH_ON_DISABLED  # it stopped (at once here), then left quick stop
        self.state = after
        if after == S.OPERATION_ENABLED and before != after:
            return Action(Act.ENABLE, 0.0, None)
        if before == S.OPERATION_ENABLED and after != before:
            return Action(Act.DISABLE, 0.0, None)
        if before == S.FAULT and after != before:
            self._bus.frames.append(self._emcy(p.EMCY_RESET, 0))  # the errors are reset
            return Action(Act.CLEAR_FAULT, 0.0, None)
        if after == S.OPERATION_ENABLED and self.mode == p.CST:
            target = self.values.get(p.TARGET_TORQUE, 0)
            most = self._object(p.MAX_TORQUE) if self._has(p.MAX_TORQUE) else 32767
            self.clipping = abs(target) > most
            return Action(Act.TORQUE, max(-most, min(most, target)) * self.step, None)
        return Action(Act.OTHER, 0.0, None)

    def _quick_stop_ends(self) -> bool:
        """Whether a quick stop ends in switch on disabled (0x605A 0 to 4), not in quick
        stop active (5 to 8), as CiA 402 has it; without the object, the former."""
        return not self._has(QUICK_STOP_OPTION) or self._object(QUICK_STOP_OPTION) <= 4

    def _consumed_id(self) -> int:
        """The heartbeat 0x1016 watches (0x700 + its producer), 0 if none."""
        if not self._has(p.HEARTBEAT_CONSUMER):
            return 0
        entry = self._object(p.HEARTBEAT_CONSUMER, 1)
        return 0x700 + (entry >> 16 & 0x7F) if entry & 0xFFFF else 0

    def watch(self) -> FaultCode | None:
        """Run in real time, between frames: the controller's heartbeat (0x1016) or the SYNC
        (``sync_watch_periods`` of 0x1006) silent too long, while it commands torque, is a fault."""
        if self.state != S.OPERATION_ENABLED or not self.operational:
            return None
        now = self.now()
        consumer = self._object(p.HEARTBEAT_CONSUMER, 1) & 0xFFFF if self._has(p.HEARTBEAT_CONSUMER) else 0
        if consumer and self._last_master is not None and now - self._last_master > consumer * 1e-3:
            return FaultCode.HEARTBEAT_LOST
        cycle = self._object(p.COMMUNICATION_CYCLE) if self._has(p.COMMUNICATION_CYCLE) else 0
        periods = self.quirks.sync_watch_periods
        if (
            cycle
            and periods
            and self._last_sync is not None
            and now - self._last_sync > periods * cycle * 1e-6
        ):
            return FaultCode.SYNC_LOST
        return None

    def _emcy(self, code: int, register: int) -> Frame:
        return self.db.encode("EMCY", {"ErrorCode": code, "ErrorRegister": register, "ManufacturerError": 0})

    def _heartbeat(self) -> None:
        self._syncs += 1
        period_ms = self.heartbeat_ms
        every = max(1, round(period_ms * self.rate_hz / 1000.0)) if period_ms else 0
        if every and self._syncs % every == 0:
            state = self.db.nmt_codes.get(self.node.nmt.state, self.db.nmt_codes["PRE-OPERATIONAL"])
            self._bus.frames.append(self.db.encode("Heartbeat", {"NMT_State": state}))

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        if not self.operational or not self.tpdo.enabled:
            return None
        self._shown.append(self.statusword())
        self.values.update(
            {
                p.STATUSWORD_OBJECT: self._shown[0],
                p.POSITION_ACTUAL: counts,
                p.TORQUE_ACTUAL: max(
                    -32768, min(32767, round(self.measured / self.step))
                ),  # 0x6077: measured
                p.MODES_DISPLAY: self.mode,
                p.VELOCITY_ACTUAL: round(velocity / TWO_PI * self.counts_per_revolution),  # inc/s
            }
        )
        for var in self.tpdo.map:
            var.raw = self.values.get(var.index, 0)
        data = bytes(self.tpdo.data)
        every = self.tpdo.trans_type
        if 1 <= every <= 240:  # synchronous: every so many SYNCs
            if self._syncs % every:
                return None
        elif data == self._last_tpdo:  # acyclic or event-driven: sent on change
            return None
        self._last_tpdo = data
        return self.tpdo.cob_id, data

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        # the drive's own faults (watchdog, injected) move the state machine to FAULT, and
        # say why in an EMCY; the statusword goes out with the next TPDO1
        if state == DriveState.FAULT:
            if self.state != S.FAULT:
                self.state = S.FAULT
                code, register = EMCY.get(fault, GENERIC)
                return [self._emcy(code, register)]
        elif state == DriveState.DISABLED and self.state == S.OPERATION_ENABLED:  # disabled itself
            self.state = S.SWITCH_ON_DISABLED
        return []
