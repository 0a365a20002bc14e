"""CiA 402 cyclic synchronous torque (mode 10) as a drive profile, over CANopen PDOs.

``dbc/cia402_cst.dbc`` holds the frames (node 1; TPDO1 is 0x180 + node, RPDO1 0x200 +
node).  Each tick the controller sends RPDO1 (controlword, target torque 0x6071 in
thousandths of the rated torque, mode 10) and then SYNC; the drive applies the RPDO at
the SYNC and answers with TPDO1 (statusword, position actual value 0x6064, torque actual
value 0x6077).  Start-up: NMT start, then the controlword walks the state machine as
the statusword answers (shutdown, switch on, enable operation; one fault reset if the
drive starts in fault).  Shutdown: zero torque, then the shutdown command.

The state machine is written as plain tables of masks and values.
"""

from __future__ import annotations

from pathlib import Path

import can

from drive.core.encoder import quantum
from drive.core.units import round_to_step
from drive.errors import ConfigError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import DriveProfile, DriveState, Event, Frame, Position, State

CIA402_DBC = builtin_dbc("cia402_cst.dbc")
CST = 10  # modes of operation: cyclic synchronous torque

# statusword: state -> (mask, value), CiA 402 table
STATES: dict[str, tuple[int, int]] = {
    "NOT_READY_TO_SWITCH_ON": (0x4F, 0x00),
    "SWITCH_ON_DISABLED": (0x4F, 0x40),
    "READY_TO_SWITCH_ON": (0x6F, 0x21),
    "SWITCHED_ON": (0x6F, 0x23),
    "OPERATION_ENABLED": (0x6F, 0x27),
    "QUICK_STOP_ACTIVE": (0x6F, 0x07),
    "FAULT_REACTION_ACTIVE": (0x4F, 0x0F),
    "FAULT": (0x4F, 0x08),
}
# the statusword a drive reports in each state
STATUSWORD = {name: value for name, (_, value) in STATES.items()}

# controlword commands
SHUTDOWN = 0x06
SWITCH_ON = 0x07
ENABLE_OPERATION = 0x0F
DISABLE_VOLTAGE = 0x00
QUICK_STOP = 0x02
FAULT_RESET = 0x80

# the command that moves a drive one step towards OPERATION_ENABLED
TOWARDS_ENABLED = {
    "SWITCH_ON_DISABLED": SHUTDOWN,
    "READY_TO_SWITCH_ON": SWITCH_ON,
    "SWITCHED_ON": ENABLE_OPERATION,
    "QUICK_STOP_ACTIVE": DISABLE_VOLTAGE,
}


def state_of(statusword: int) -> str:
    for name, (mask, value) in STATES.items():
        if statusword & mask == value:
            return name
    return "NOT_READY_TO_SWITCH_ON"


def command_of(controlword: int, previous: int) -> str:
    """The device-control command a controlword gives (CiA 402 bit patterns)."""
    if controlword & 0x80 and not previous & 0x80:
        return "fault_reset"
    if not controlword & 0x02:
        return "disable_voltage"
    if not controlword & 0x04:
        return "quick_stop"
    if not controlword & 0x01:
        return "shutdown"
    if not controlword & 0x08:
        return "switch_on"
    return "enable_operation"


# drive side: (state, command) -> next state
TRANSITIONS: dict[tuple[str, str], str] = {
    ("SWITCH_ON_DISABLED", "shutdown"): "READY_TO_SWITCH_ON",
    ("READY_TO_SWITCH_ON", "switch_on"): "SWITCHED_ON",
    ("READY_TO_SWITCH_ON", "enable_operation"): "OPERATION_ENABLED",
    ("READY_TO_SWITCH_ON", "disable_voltage"): "SWITCH_ON_DISABLED",
    ("READY_TO_SWITCH_ON", "quick_stop"): "SWITCH_ON_DISABLED",
    ("SWITCHED_ON", "enable_operation"): "OPERATION_ENABLED",
    ("SWITCHED_ON", "shutdown"): "READY_TO_SWITCH_ON",
    ("SWITCHED_ON", "disable_voltage"): "SWITCH_ON_DISABLED",
    ("SWITCHED_ON", "quick_stop"): "SWITCH_ON_DISABLED",
    ("OPERATION_ENABLED", "shutdown"): "READY_TO_SWITCH_ON",
    ("OPERATION_ENABLED", "switch_on"): "SWITCHED_ON",
    ("OPERATION_ENABLED", "disable_voltage"): "SWITCH_ON_DISABLED",
    ("OPERATION_ENABLED", "quick_stop"): "QUICK_STOP_ACTIVE",
    ("QUICK_STOP_ACTIVE", "disable_voltage"): "SWITCH_ON_DISABLED",
    ("FAULT", "fault_reset"): "SWITCH_ON_DISABLED",
}


class CiA402Database(NodeMessages):
    """The PDO, SYNC and NMT frames of one node."""

    def __init__(self, node_id: int, dbc: str | Path = CIA402_DBC) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigError(f"CANopen node_id must be between 1 and 127, got {node_id}")
        super().__init__(dbc, ("NMT", "SYNC", "TPDO1", "RPDO1"), "CiA 402 profile")
        self.node_id = node_id
        # the DBC is written for node 1: PDO ids move with the node id, NMT and SYNC do not
        m = self.messages
        self._set_ids(
            {
                "NMT": m["NMT"].frame_id,
                "SYNC": m["SYNC"].frame_id,
                "TPDO1": m["TPDO1"].frame_id + node_id - 1,
                "RPDO1": m["RPDO1"].frame_id + node_id - 1,
            }
        )


class CiA402Profile(DriveProfile):
    name = "cia402"
    answers = True

    def __init__(self, node_id: int, rated_torque: float, encoder_bits: int, dbc: str | Path = CIA402_DBC):
        if not rated_torque > 0:
            raise ConfigError(f"rated_torque (0x6076) must be > 0 N m, got {rated_torque}")
        self.db = CiA402Database(node_id, dbc)
        self.step = self.quantum = rated_torque / 1000.0  # N m per unit of 0x6071
        self.rated = rated_torque
        self.q = quantum(encoder_bits)
        self._out: list[Frame] = []
        self._starting = False
        self._reset_sent = False
        self._sync = self.db.encode("SYNC", {})
        # the per-tick PDOs, compiled from the DBC and checked against cantools
        m = self.db.messages
        self._rpdo_id = self.db.ids["RPDO1"]
        self._rpdo_layout = Layout(m["RPDO1"], ("Controlword", "TargetTorque", "ModesOfOperation"))
        self._tpdo_layout = Layout(m["TPDO1"], ("Statusword", "PositionActual", "TorqueActual"))

    def _rpdo(self, controlword: int, torque: float) -> list[Frame]:
        permille = round(torque / self.step)
        return [(self._rpdo_id, self._rpdo_layout.encode((controlword, permille, CST))), self._sync]

    def startup(self) -> list[Frame]:
        self._starting = True
        self._reset_sent = False
        start = self.db.encode("NMT", {"NMT_Command": 1, "NMT_Node": self.db.node_id})
        return [start, *self._rpdo(SHUTDOWN, 0.0)]

    def command(self, torque: float, sample: int = 0) -> list[Frame]:
        return self._rpdo(ENABLE_OPERATION, torque)

    def shutdown(self) -> list[Frame]:
        self._starting = False
        return [*self._rpdo(ENABLE_OPERATION, 0.0), *self._rpdo(SHUTDOWN, 0.0)]

    def outbox(self) -> list[Frame]:
        out, self._out = self._out, []
        return out

    def handle(self, msg: can.Message) -> Event | None:
        if self.db.names.get(msg.arbitration_id) != "TPDO1":
            return None
        statusword, position, torque = self._tpdo_layout.decode(msg.data)
        state = state_of(statusword)
        applied = torque * self.step
        if state == "OPERATION_ENABLED":
            self._starting = False
            return Position(position * self.q, State(DriveState.ENABLED, applied_torque=applied))
        if state in ("FAULT", "FAULT_REACTION_ACTIVE"):
            if self._starting and not self._reset_sent:  # one fault reset at start-up
                self._reset_sent = True
                self._out += self._rpdo(FAULT_RESET, 0.0)
                return State(DriveState.DISABLED)
            return State(DriveState.FAULT, f"statusword 0x{statusword:04X} ({state})")
        if self._starting and state in TOWARDS_ENABLED:
            self._out += self._rpdo(TOWARDS_ENABLED[state], 0.0)
        return State(DriveState.DISABLED)

    def quantize(self, torque: float) -> float:
        return round_to_step(torque, self.step)

    def receive_ids(self) -> list[int]:
        return [self.db.ids["TPDO1"]]

    def check_torque_limit(self, limit: float) -> None:
        if limit > 32.767 * self.rated:
            raise ConfigError(
                f"target torque 0x6071 spans ±32767 thousandths of the rated {self.rated:g} N m, "
                f"which cannot hold the torque limit {limit:g} N m"
            )

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        return [(5, 1.0), (0, 1.0), (8, 1.0)] + ([(8, 1.0 / telemetry_every)] * 3 if telemetry_every else [])

    def message_name(self, arbitration_id: int) -> str:
        return self.db.names.get(arbitration_id) or super().message_name(arbitration_id)
