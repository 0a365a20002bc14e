"""CiA 402 cyclic synchronous torque (mode 10) over CANopen: the one description both the
controller's profile and the emulated drive use.

``dbc/cia402_cst.dbc`` holds the frames (node 1; TPDO1 is 0x180 + node, RPDO1 0x200 +
node, the heartbeat 0x700 + node); this module holds the rest of the protocol: the
object indices, the PDO mapping those frames need, the statusword and controlword tables
of the device-control state machine, and the scaling of torque and time.

Each tick the controller sends RPDO1 (controlword, target torque 0x6071 in thousandths of
the rated torque 0x6076, mode 10) and the bus gets one SYNC; the drive applies the RPDO
at the SYNC and answers with TPDO1 (statusword, position actual value 0x6064, torque
actual value 0x6077).  The drive's time is counted in SYNCs: a TPDO1 is placed at the
newest SYNC sent before it arrived (:class:`drive.protocol.drivetime.SyncGrid`), so a
lost one counts as a gap.  Before that, :mod:`drive.runtime.canopen_setup` configures the
drive by SDO (mapping, mode, interpolation period, heartbeat) and starts it (NMT); the
profile then walks the state machine in answer to each TPDO1, under SYNCs produced at the
loop's rate, resets a fault with retries when asked to, and consumes the heartbeat.
"""

from __future__ import annotations

import math
from collections import deque
from enum import IntEnum
from pathlib import Path
from typing import Any

import can

from drive.core.encoder import quantum
from drive.core.units import round_to_step
from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.drivetime import SyncGrid
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import DriveProfile, Event, Frame, Position, State
from drive.protocol.states import DriveState, TextEnum

CIA402_DBC = builtin_dbc("cia402_cst.dbc")
CIA402_EDS = builtin_dbc("cia402_cst.eds")  # a generic CST drive; the emulated drive's
CST = 10  # modes of operation: cyclic synchronous torque

# Objects (CiA 301 communication, CiA 402 drive profile)
DEVICE_TYPE = 0x1000  # low 16 bits: the device profile, 402
COMMUNICATION_CYCLE = 0x1006  # SYNC period, µs
HEARTBEAT_TIME = 0x1017  # producer heartbeat time, ms
RPDO1_COMMUNICATION, RPDO1_MAPPING_OBJECT = 0x1400, 0x1600
TPDO1_COMMUNICATION, TPDO1_MAPPING_OBJECT = 0x1800, 0x1A00
CONTROLWORD = 0x6040
STATUSWORD_OBJECT = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
RATED_TORQUE = 0x6076  # mN m
TORQUE_ACTUAL = 0x6077
ENCODER_RESOLUTION = 0x608F  # sub 1 increments per sub 2 motor revolutions
INTERPOLATION_PERIOD = 0x60C2  # sub 1 value, sub 2 index: value × 10^index s
SUPPORTED_MODES = 0x6502  # bit CST - 1 set: mode 10 supported
CST_SUPPORTED = 1 << (CST - 1)  # that bit of 0x6502

# The PDO mapping the DBC's frames need: (index, subindex, bits) in the order of the
# DBC's signals (a test holds the two together); both synchronous
RPDO1_MAPPING = ((CONTROLWORD, 0, 16), (TARGET_TORQUE, 0, 16), (MODES_OF_OPERATION, 0, 8))
TPDO1_MAPPING = ((STATUSWORD_OBJECT, 0, 16), (POSITION_ACTUAL, 0, 32), (TORQUE_ACTUAL, 0, 16))
SYNCHRONOUS = 1  # transmission type: every SYNC
OBJECT_NAMES = {
    CONTROLWORD: "controlword",
    STATUSWORD_OBJECT: "statusword",
    MODES_OF_OPERATION: "modes of operation",
    MODES_DISPLAY: "modes of operation display",
    POSITION_ACTUAL: "position actual value",
    VELOCITY_ACTUAL: "velocity actual value",
    TARGET_TORQUE: "target torque",
    TORQUE_ACTUAL: "torque actual value",
}


NODE_IDS: tuple[int, int] = (1, 127)  # CANopen: 0 addresses every node
MASTER_ID = 127  # the controller's own node id, by default: its heartbeat is 0x700 + it
HEARTBEAT_CONSUMER = 0x1016  # sub 1: (producer node id << 16) | consumer time, ms
EMCY_RESET = 0x0000  # the EMCY code that says the errors were reset


def emcy_said(code: int, register: int, names: dict[int, str]) -> str:
    """An EMCY's error code as the standards name it (CiA 301, 402), and its error register."""
    name = names.get(code) or names.get(code & 0xFF00) or "device specific"
    return f"EMCY 0x{code:04X} ({name}), error register 0x{register:02X}"


class CiA402State(TextEnum):
    """The states of the CiA 402 device-control state machine, by their names in the standard."""

    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"


class CiA402Command(IntEnum):
    """The device-control commands, each the controlword that gives it (CiA 402's bit patterns)."""

    SHUTDOWN = 0x06
    SWITCH_ON = 0x07
    ENABLE_OPERATION = 0x0F
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    FAULT_RESET = 0x80


# statusword: state -> (mask, value), CiA 402 table
STATES: dict[CiA402State, tuple[int, int]] = {
    CiA402State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    CiA402State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    CiA402State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    CiA402State.SWITCHED_ON: (0x6F, 0x23),
    CiA402State.OPERATION_ENABLED: (0x6F, 0x27),
    CiA402State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    CiA402State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    CiA402State.FAULT: (0x4F, 0x08),
}
# the statusword a drive reports in each state
STATUSWORD = {name: value for name, (_, value) in STATES.items()}
# statusword bit 12 in the cyclic synchronous modes: the drive follows the target value
FOLLOWS_TARGET = 0x1000
WARNING = 0x0080  # statusword bit 7: a warning, the drive still runs
MAX_TORQUE = 0x6072  # per mille of the rated torque
GEAR_RATIO = 0x6091  # sub 1 motor, sub 2 shaft revolutions
POSITION_LIMIT = 0x607D  # software position limit: sub 1 min, sub 2 max, increments (0, 0: none)
POLARITY = 0x607E
SYNC_WINDOW = 0x1007  # µs after a SYNC in which a synchronous RPDO is taken
SYNC_WINDOW_SHARE = 0.8  # of the period: the window the set-up writes, the loop answers within

# read on every tick: a module name costs less than the enum's attribute
_ENABLE_OPERATION = CiA402Command.ENABLE_OPERATION
# the command that moves a drive one step towards OPERATION_ENABLED
TOWARDS_ENABLED = {
    CiA402State.SWITCH_ON_DISABLED: CiA402Command.SHUTDOWN,
    CiA402State.READY_TO_SWITCH_ON: CiA402Command.SWITCH_ON,
    CiA402State.SWITCHED_ON: CiA402Command.ENABLE_OPERATION,
    CiA402State.QUICK_STOP_ACTIVE: CiA402Command.DISABLE_VOLTAGE,
}


def state_of(statusword: int) -> CiA402State:
    for name, (mask, value) in STATES.items():
        if statusword & mask == value:
            return name
    return CiA402State.NOT_READY_TO_SWITCH_ON


def command_of(controlword: int, previous: int) -> CiA402Command:
    """The device-control command a controlword gives (CiA 402 bit patterns)."""
    if controlword & 0x80 and not previous & 0x80:
        return CiA402Command.FAULT_RESET
    if not controlword & 0x02:
        return CiA402Command.DISABLE_VOLTAGE
    if not controlword & 0x04:
        return CiA402Command.QUICK_STOP
    if not controlword & 0x01:
        return CiA402Command.SHUTDOWN
    if not controlword & 0x08:
        return CiA402Command.SWITCH_ON
    return CiA402Command.ENABLE_OPERATION


# drive side: (state, command) -> next state
TRANSITIONS: dict[tuple[CiA402State, CiA402Command], CiA402State] = {
    (CiA402State.SWITCH_ON_DISABLED, CiA402Command.SHUTDOWN): CiA402State.READY_TO_SWITCH_ON,
    (CiA402State.READY_TO_SWITCH_ON, CiA402Command.SWITCH_ON): CiA402State.SWITCHED_ON,
    (CiA402State.READY_TO_SWITCH_ON, CiA402Command.ENABLE_OPERATION): CiA402State.OPERATION_ENABLED,
    (CiA402State.READY_TO_SWITCH_ON, CiA402Command.DISABLE_VOLTAGE): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.READY_TO_SWITCH_ON, CiA402Command.QUICK_STOP): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.SWITCHED_ON, CiA402Command.ENABLE_OPERATION): CiA402State.OPERATION_ENABLED,
    (CiA402State.SWITCHED_ON, CiA402Command.SHUTDOWN): CiA402State.READY_TO_SWITCH_ON,
    (CiA402State.SWITCHED_ON, CiA402Command.DISABLE_VOLTAGE): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.SWITCHED_ON, CiA402Command.QUICK_STOP): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.OPERATION_ENABLED, CiA402Command.SHUTDOWN): CiA402State.READY_TO_SWITCH_ON,
    (CiA402State.OPERATION_ENABLED, CiA402Command.SWITCH_ON): CiA402State.SWITCHED_ON,
    (CiA402State.OPERATION_ENABLED, CiA402Command.DISABLE_VOLTAGE): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.OPERATION_ENABLED, CiA402Command.QUICK_STOP): CiA402State.QUICK_STOP_ACTIVE,
    (CiA402State.QUICK_STOP_ACTIVE, CiA402Command.DISABLE_VOLTAGE): CiA402State.SWITCH_ON_DISABLED,
    (CiA402State.FAULT, CiA402Command.FAULT_RESET): CiA402State.SWITCH_ON_DISABLED,
}


def import_canopen() -> Any:
    """python-canopen, which the SDO set-up and the emulated drive use; a ConfigError that
    names the extra if it is not installed."""
    try:
        import canopen
    except ImportError:
        raise ConfigError(
            "profile cia402 needs python-canopen: pip install 'friction-drive[cia402]'"
        ) from None
    return canopen


# --- scaling ---------------------------------------------------------------------------


def torque_step(rated_torque: float) -> float:
    """N m per unit of 0x6071 and 0x6077: a thousandth of the rated torque."""
    return rated_torque / 1000.0


def counts_per_revolution(encoder_bits: int) -> int:
    return 1 << encoder_bits


def interpolation_period(
    dt: float, low: int = -9, high: int = 0, prefer: int | None = None
) -> tuple[int, int]:
    """0x60C2 for the period ``dt`` (s): ``(value, index)`` with value × 10^index = dt,
    value an UNSIGNED8 and the index within ``[low, high]`` (what the drive's EDS allows;
    ``prefer``, its default, first where it can say ``dt``)."""
    indices = [i for i in range(high, low - 1, -1)]
    if prefer in indices:
        indices.remove(prefer)
        indices.insert(0, prefer)
    for index in indices:
        value = round(dt / 10.0**index)
        if 1 <= value <= 255 and math.isclose(value * 10.0**index, dt, rel_tol=1e-9):
            return value, index
    allowed = "" if (low, high) == (-9, 0) else f" and the index from {low} to {high}, as its EDS allows"
    raise ConfigError(
        f"rate_hz {1 / dt:g}: the period {dt * 1e6:g} µs is not value × 10^index with value "
        f"1 to 255{allowed}, as 0x60C2 (interpolation time period) needs; choose a rate such as "
        "1000, 2000 or 4000" + (" that it can say" if allowed else "")
    )


def describe_mapping(mapping: tuple[tuple[int, int, int], ...]) -> str:
    return ", ".join(f"0x{i:04X}:{s} ({OBJECT_NAMES.get(i, 'object')}, {b} bits)" for i, s, b in mapping) or (
        "nothing"
    )


class CiA402Database(NodeMessages):
    """The PDO, SYNC, NMT, EMCY and heartbeat frames of one node, and the controller's
    heartbeat (``master_id``: its node id)."""

    MESSAGES = ("NMT", "SYNC", "TPDO1", "RPDO1", "Heartbeat", "EMCY", "MasterHeartbeat")

    def __init__(self, node_id: int, dbc: str | Path = CIA402_DBC, master_id: int = MASTER_ID) -> None:
        low, high = NODE_IDS
        if not low <= node_id <= high:
            raise ConfigError(f"CANopen node_id: expected a number from {low} to {high}, got {node_id}")
        super().__init__(dbc, self.MESSAGES, "CiA 402 profile")
        self.node_id = node_id
        self.master_id = master_id
        # the DBC is written for node 1 and master 127: node-addressed ids move with the
        # node id, the controller's heartbeat with its own, NMT and SYNC do not
        m = self.messages
        moved = {"NMT": 0, "SYNC": 0, "MasterHeartbeat": master_id - MASTER_ID}
        self._set_ids({name: m[name].frame_id + moved.get(name, node_id - 1) for name in self.MESSAGES})
        codes = m["EMCY"].get_signal_by_name("ErrorCode").choices or {}
        self.emcy_codes = {int(value): str(name) for value, name in codes.items()}
        self.sdo_response = 0x580 + node_id  # python-canopen's SDO client reads these
        self.sdo_request = 0x600 + node_id  # and sends these
        # NMT states of the heartbeat (CiA 301), by the names of the DBC's table
        choices = m["Heartbeat"].get_signal_by_name("NMT_State").choices or {}
        self.nmt_states = {int(value): str(name) for value, name in choices.items()}
        self.nmt_codes = {name: value for value, name in self.nmt_states.items()}


class CiA402Profile(DriveProfile):
    """The controller's side; :meth:`set_rated` and :meth:`monitor_heartbeat` take what the
    SDO set-up read from the drive.

    ``rated_torque`` ``None``: 0x6076 is read from the drive at set-up.  A fault is reset
    only when asked (:meth:`clear_fault`), with up to ``fault_reset_tries`` rising edges of
    controlword bit 7, each given ``fault_reset_s`` of drive time, as python-canopen's
    ``BaseNode402.reset_from_fault`` does; the statusword may lag meanwhile.
    """

    # 0x607E flips positions and speeds in the position and velocity modes only (csp/csv),
    # not in the cyclic torque mode run here: the fix is the vendor's encoder or motor polarity
    direction_fix = "the drive's encoder or motor polarity (its vendor's object; 0x607E covers csp/csv only)"

    name = "cia402"
    answers = True
    cycle_window = SYNC_WINDOW_SHARE  # the RPDOs go out within 0x1007 after the SYNC
    command_delay = 1  # the RPDO answering a SYNC's TPDO1 is taken at the next SYNC
    # a TPDO1 reports 0x6077 of the sample that ended at its SYNC: the command taken at the
    # SYNC before, or (a drive that applies one SYNC later) the one before it; more where a
    # gateway delays the drive's frames (cia402.torque_actual_among)
    reports_among = 3
    resets_itself = True  # retries and times out its own fault reset

    def __init__(
        self,
        node_id: int,
        rated_torque: float | None,
        encoder_bits: int,
        rate_hz: float = 1000.0,
        fault_reset_s: float = 0.4,
        fault_reset_tries: int = 3,
        dbc: str | Path = CIA402_DBC,
        torque_actual_band: float = 0.1,
        torque_actual_among: int = 3,
        master_id: int = MASTER_ID,
        master_heartbeat_ms: int = 0,
    ) -> None:
        """``torque_actual_band``: how far 0x6077, measured from the currents, may stray
        from the torque applied, in rated torques; ``torque_actual_among``: of how many of
        the last commands it may be; ``master_heartbeat_ms``: the controller's own heartbeat
        period (0: none), which the drive consumes by 0x1016."""
        self.reports_among = torque_actual_among
        self.master_heartbeat_ms = master_heartbeat_ms
        self.db = CiA402Database(node_id, dbc, master_id)
        self.band_of_rated = torque_actual_band
        self.rated: float | None = None
        self.step = self.quantum = torque_step(1.0)
        if rated_torque is not None:
            self.set_rated(rated_torque)
        self.q = quantum(encoder_bits)
        self.rate_hz = rate_hz
        self.reset_samples = max(1, math.ceil(fault_reset_s * rate_hz))
        self.reset_tries = fault_reset_tries
        self.heartbeat_ms = 0
        self._heartbeat_limit = 0  # TPDO1s without a heartbeat before the drive is lost (0: off)
        self._since_heartbeat = 0
        self._out: list[Frame] = []
        self._starting = False
        self._resetting = False
        self._tries = 0
        self._waited = 0
        self._edge_high = False
        self.waiting_for = ""  # what start-up waits for, for the timeout's message
        self._sync = self.db.encode("SYNC", {})
        self._sync_id = self._sync[0]
        self.max_torque: float | None = None  # N m, of 0x6072 (max torque), read at set-up
        self._torques: deque[float] = deque(maxlen=torque_actual_among)  # the last commands
        self.emcy: list[str] = []  # each EMCY received, as said
        self.warnings = 0  # TPDO1s with the warning bit (statusword bit 7) set
        self.clipped = 0  # TPDO1s with bit 12 clear under a command beyond 0x6072
        self.limits: tuple[float, float] | None = None  # rad, of 0x607D, read at set-up
        self.syncs = SyncGrid()
        self._sample = -1  # of the last TPDO1 placed
        # the per-tick PDOs, compiled from the DBC and checked against cantools
        m = self.db.messages
        self._rpdo_id = self.db.ids["RPDO1"]
        self._rpdo_layout = Layout(m["RPDO1"], ("Controlword", "TargetTorque", "ModesOfOperation"))
        self._tpdo_layout = Layout(m["TPDO1"], ("Statusword", "PositionActual", "TorqueActual"))

    def set_rated(self, rated_torque: float) -> None:
        if not rated_torque > 0:
            raise ConfigError(f"rated_torque (0x6076) must be > 0 N m, got {rated_torque}")
        self.rated = rated_torque
        self.step = self.quantum = torque_step(rated_torque)
        self.measured_band = self.band_of_rated * rated_torque

    def monitor_heartbeat(self, period_ms: int) -> None:
        """Consume the heartbeat: silent for 1.5 periods (counted in TPDO1s, the drive's
        samples) is a lost drive."""
        self.heartbeat_ms = period_ms
        self._heartbeat_limit = math.ceil(1.5 * period_ms * self.rate_hz / 1000.0) if period_ms else 0
        self._since_heartbeat = 0

    def commanded(self, msg: can.Message) -> float | None:
        if msg.arbitration_id != self._rpdo_id:
            return None
        return float(self._rpdo_layout.decode(msg.data)[1]) * self.step

    def stops(self, msg: can.Message) -> bool:
        if msg.arbitration_id != self._rpdo_id:
            return False
        controlword = int(self._rpdo_layout.decode(msg.data)[0])
        return controlword & _ENABLE_OPERATION != _ENABLE_OPERATION  # out of operation enabled

    def _rpdo(self, controlword: int, torque: float) -> Frame:
        permille = round(torque / self.step)
        return self._rpdo_id, self._rpdo_layout.encode((controlword, permille, CST))

    def startup(self) -> list[Frame]:
        self._starting = True
        self.waiting_for = "no TPDO1 yet"
        return [self._rpdo(CiA402Command.SHUTDOWN, 0.0)]

    def cycle_frames(self) -> list[Frame]:
        return [self._sync]

    def periodic(self) -> list[tuple[int, Frame]]:
        if not self.master_heartbeat_ms:
            return []
        every = max(1, round(self.master_heartbeat_ms * self.rate_hz / 1000.0))
        beat = self.db.encode("MasterHeartbeat", {"NMT_State": self.db.nmt_codes["OPERATIONAL"]})
        return [(every, beat)]

    def notes(self) -> list[str]:
        said = []
        if self.emcy:
            more = f" ({len(self.emcy)} in all)" if len(self.emcy) > 1 else ""
            said.append(f"the drive sent {self.emcy[-1]}{more}")
        if self.warnings:
            said.append(f"the drive set its warning bit (statusword bit 7) in {self.warnings} TPDO1s")
        if self.clipped:
            said.append(
                f"the drive clipped the target torque at 0x6072 ({self.max_torque:g} N m) in {self.clipped} "
                "TPDO1s (bit 12 clear)"
            )
        return said

    def cycle_sent(self, arbitration_id: int, t: float) -> None:
        if arbitration_id == self._sync_id:
            self.syncs.synced(t)

    def command(self, torque: float, sample: int = 0) -> list[Frame]:
        self._torques.append(torque)
        return [self._rpdo(_ENABLE_OPERATION, torque)]

    def shutdown(self) -> list[Frame]:
        # one PDO, taken at the next SYNC: target torque zero, and out of operation enabled
        self._starting = self._resetting = False
        return [self._rpdo(CiA402Command.SHUTDOWN, 0.0)]

    def clear_fault(self) -> list[Frame]:
        self._resetting = True
        self._tries = self._waited = 0
        self._edge_high = False
        return [self._rpdo(CiA402Command.SHUTDOWN, 0.0)]  # bit 7 low: the reset is its rising edge

    def outbox(self) -> list[Frame]:
        out, self._out = self._out, []
        return out

    def handle(self, msg: can.Message) -> Event | None:
        name = self.db.names.get(msg.arbitration_id)
        if name == "TPDO1":
            return self._tpdo(msg.data, float(msg.timestamp))
        if name == "EMCY":
            v = self.db.decode(name, msg.data)
            code = int(v["ErrorCode"])
            said = emcy_said(code, int(v["ErrorRegister"]), self.db.emcy_codes)
            self.emcy.append(said)
            return None
        if name == "Heartbeat" and msg.data:
            self._since_heartbeat = 0
            nmt = msg.data[0] & 0x7F
            if self._heartbeat_limit and nmt != self.db.nmt_codes["OPERATIONAL"]:
                said = self.db.nmt_states.get(nmt, f"state {nmt}")
                return State(DriveState.FAULT, f"the drive left OPERATIONAL: its heartbeat says {said}")
        return None

    def _place(self, t: float) -> int:
        """The SYNC a TPDO1 answers.  A second TPDO1 for one SYNC (synchronous transmission
        sends one) is dropped, as a repetition is: the one before it answered the SYNC
        before and came after this one went out (a drive or a host late by a period), or
        it is a repetition or another sender's; the drive's time goes on from the SYNCs."""
        sample = self.syncs.place(t)
        if sample <= self._sample:
            raise FrameError(
                f"TPDO1: a second frame for SYNC {sample} (the drive sends one per SYNC): the one "
                "before came late, or a repetition, or another sender's",
                True,
            )
        self._sample = sample
        return sample

    def _tpdo(self, data: bytes | bytearray, t: float) -> Event | None:
        statusword, position, torque = self._tpdo_layout.decode(data)
        self._since_heartbeat += 1
        if self._heartbeat_limit and self._since_heartbeat > self._heartbeat_limit:
            return State(
                DriveState.FAULT,
                f"no heartbeat for {self._since_heartbeat} samples (producer time 0x1017 = "
                f"{self.heartbeat_ms} ms): the drive's NMT state is unknown",
            )
        state = state_of(statusword)
        said = f"statusword 0x{statusword:04X} ({state})"
        if statusword & WARNING:
            self.warnings += 1
        if state in (CiA402State.FAULT, CiA402State.FAULT_REACTION_ACTIVE):
            if self.emcy and not self._resetting:  # why, where the drive said
                said += f"; it sent {self.emcy[-1]}"
            return self._fault(state, said)
        self._resetting = False
        if state == CiA402State.OPERATION_ENABLED:
            follows = statusword & FOLLOWS_TARGET
            if follows or (not self._starting and self._clipping()):
                # bit 12 clears where 0x6072 clips the target (Synapticon): the torque
                # actual value says how much, as saturation
                self.clipped += not follows
                self._starting = False
                return Position(
                    position * self.q,
                    State(DriveState.ENABLED, applied_torque=torque * self.step),
                    self._place(t),
                )
            why = f"{said}, bit 12 clear: the drive does not follow the target torque"
            if not self._starting:
                return State(DriveState.FAULT, why)
            self.waiting_for = why
            return State(DriveState.DISABLED)
        if self._starting:
            self.waiting_for = said
            if state in TOWARDS_ENABLED:
                self._out.append(self._rpdo(TOWARDS_ENABLED[state], 0.0))
        return State(DriveState.DISABLED, detail=said)

    def _clipping(self) -> bool:
        """Whether one of the commands the drive may be applying is beyond 0x6072."""
        most = self.max_torque
        return most is not None and any(abs(t) > most for t in self._torques)

    def _fault(self, state: CiA402State, said: str) -> State | None:
        """The fault as the loop should see it; ``None`` while a reset is under way (the
        state is neither the fault from before nor a new one yet)."""
        if not self._resetting:
            return State(DriveState.FAULT, said)
        self.waiting_for = f"{said}, fault reset {self._tries} of {self.reset_tries}"
        if state == CiA402State.FAULT_REACTION_ACTIVE:  # the standard ignores a reset until the reaction ends
            return None
        if not self._edge_high:
            self._out.append(self._rpdo(CiA402Command.FAULT_RESET, 0.0))
            self._edge_high = True
            self._tries += 1
            self._waited = 0
            return None
        self._waited += 1
        if self._waited < self.reset_samples:  # the reset under way, or a statusword that lags
            return None
        if self._tries >= self.reset_tries:
            self._resetting = False
            ms = 1e3 * self.reset_samples / self.rate_hz
            return State(
                DriveState.FAULT, f"{said}: still in fault after {self._tries} fault resets, {ms:g} ms each"
            )
        self._out.append(self._rpdo(CiA402Command.SHUTDOWN, 0.0))  # bit 7 low again, for the next edge
        self._edge_high = False
        return None

    def quantize(self, torque: float) -> float:
        return round_to_step(torque, self.step)

    def receive_ids(self) -> list[int]:
        ids = self.db.ids
        return [ids["TPDO1"], ids["Heartbeat"], ids["EMCY"], self.db.sdo_response]

    def send_ids(self) -> list[int]:
        ids = self.db.ids
        return [ids["RPDO1"], ids["SYNC"], ids["NMT"], ids["MasterHeartbeat"], self.db.sdo_request]

    def check_torque_limit(self, limit: float) -> None:
        if self.rated is not None and limit > 32.767 * self.rated:
            raise ConfigError(
                f"target torque 0x6071 spans ±32767 thousandths of the rated {self.rated:g} N m, "
                f"which cannot hold the torque limit {limit:g} N m"
            )

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        return [(5, 1.0), (0, 1.0), (8, 1.0)] + ([(8, 1.0 / telemetry_every)] * 3 if telemetry_every else [])

    def message_name(self, arbitration_id: int) -> str:
        return self.db.names.get(arbitration_id) or super().message_name(arbitration_id)
