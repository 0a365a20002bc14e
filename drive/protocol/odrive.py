"""ODrive CAN Simple (``dbc/odrive_cansimple.dbc``) as a drive profile.

Ids are ``node_id << 5 | cmd_id``; the DBC holds node 0.  Start-up: Clear_Errors, then
Set_Controller_Mode (torque control, passthrough), a zero torque, and Set_Axis_State
CLOSED_LOOP_CONTROL; the drive is enabled when its Heartbeat reports that state with no
axis error.  Each tick sends Set_Input_Torque (float32 N m), which also feeds the axis
watchdog.  Shutdown: zero torque, then IDLE.  Position: Get_Encoder_Estimates, float32
revolutions.  ODrive frames carry no counter and no CRC.
"""

from __future__ import annotations

import math
from pathlib import Path

import can

from drive.core.units import TWO_PI, float32
from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import DriveProfile, DriveState, Event, Frame, Position, State

ODRIVE_DBC = builtin_dbc("odrive_cansimple.dbc")
# the DBC of each firmware line; 0.6 is the default
FIRMWARE_DBC = {"0.6": ODRIVE_DBC, "0.5.6": builtin_dbc("odrive_cansimple_0.5.6.dbc")}


def odrive_dbc(firmware: str) -> Path:
    try:
        return FIRMWARE_DBC[firmware]
    except KeyError:
        raise ConfigError(
            f"ODrive firmware {firmware!r}: expected one of {', '.join(FIRMWARE_DBC)}"
        ) from None


# Axis states and modes, by name in the DBC's value tables
CLOSED_LOOP = "CLOSED_LOOP_CONTROL"
IDLE = "IDLE"


class ODriveDatabase(NodeMessages):
    """The CAN Simple messages of one node, with the node's ids."""

    def __init__(self, node_id: int, dbc: str | Path = ODRIVE_DBC) -> None:
        if not 0 <= node_id <= 0x3F:
            raise ConfigError(f"ODrive node_id must be between 0 and 63, got {node_id}")
        super().__init__(
            dbc,
            (
                "Heartbeat",
                "Estop",
                "Set_Axis_State",
                "Get_Encoder_Estimates",
                "Set_Controller_Mode",
                "Set_Input_Torque",
                "Clear_Errors",
            ),
            "ODrive CAN Simple",
        )
        self.node_id = node_id
        self.lenient = True  # the firmware reads the bytes it needs and ignores the length
        self._set_ids({name: (node_id << 5) | m.frame_id for name, m in self.messages.items()})

    def choice(self, message: str, signal: str, name: str) -> int:
        sig = self.messages[message].get_signal_by_name(signal)
        for value, label in sig.choices.items():
            if str(label) == name:
                return int(value)
        raise ConfigError(f"{self.path}: {message}.{signal} has no value {name!r}")

    def label(self, message: str, signal: str, value: int) -> str:
        choices = self.messages[message].get_signal_by_name(signal).choices or {}
        return str(choices.get(value, value))


class ODriveProfile(DriveProfile):
    name = "odrive"

    def __init__(self, node_id: int = 0, dbc: str | Path = ODRIVE_DBC) -> None:
        self.db = ODriveDatabase(node_id, dbc)
        self._closed_loop = self.db.choice("Set_Axis_State", "Axis_Requested_State", CLOSED_LOOP)
        self._idle = self.db.choice("Set_Axis_State", "Axis_Requested_State", IDLE)
        self._torque_mode = self.db.choice("Set_Controller_Mode", "Control_Mode", "TORQUE_CONTROL")
        self._passthrough = self.db.choice("Set_Controller_Mode", "Input_Mode", "PASSTHROUGH")
        self._torque_id = self.db.ids["Set_Input_Torque"]
        # the per-tick frames, compiled from the DBC and checked against cantools
        self._torque = Layout(self.db.messages["Set_Input_Torque"], ("Input_Torque",))
        self._estimates = Layout(self.db.messages["Get_Encoder_Estimates"], ("Pos_Estimate", "Vel_Estimate"))

    def startup(self) -> list[Frame]:
        db = self.db
        return [
            db.encode("Clear_Errors", {s.name: 0 for s in db.messages["Clear_Errors"].signals}),
            db.encode(
                "Set_Controller_Mode", {"Control_Mode": self._torque_mode, "Input_Mode": self._passthrough}
            ),
            *self.command(0.0, 0),
            db.encode("Set_Axis_State", {"Axis_Requested_State": self._closed_loop}),
        ]

    def command(self, torque: float, sample: int = 0) -> list[Frame]:
        return [(self._torque_id, self._torque.encode((torque,)))]

    def shutdown(self) -> list[Frame]:
        return [*self.command(0.0, 0), self.db.encode("Set_Axis_State", {"Axis_Requested_State": self._idle})]

    def handle(self, msg: can.Message) -> Event | None:
        name = self.db.names.get(msg.arbitration_id)
        if name == "Get_Encoder_Estimates":
            position = self._estimates.decode(msg.data)[0]
            if not math.isfinite(position):
                raise FrameError(f"Get_Encoder_Estimates: position {position} is not finite")
            return Position(position * TWO_PI)
        if name == "Heartbeat":
            v = self.db.decode(name, msg.data)
            error = int(v["Axis_Error"])
            if error:
                return State(DriveState.FAULT, f"axis error 0x{error:X}")
            state = int(v["Axis_State"])
            return State(DriveState.ENABLED if state == self._closed_loop else DriveState.DISABLED)
        return None

    def quantize(self, torque: float) -> float:
        return float32(torque)

    def receive_ids(self) -> list[int]:
        return [self.db.ids["Heartbeat"], self.db.ids["Get_Encoder_Estimates"]]

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        m = self.db.messages
        heartbeat = m["Heartbeat"]
        # the heartbeat's cycle is in ms, and so is a 1 kHz tick; good enough for a warning
        return [
            (m["Set_Input_Torque"].length, 1.0),
            (m["Get_Encoder_Estimates"].length, 1.0),
            (heartbeat.length, 1.0 / (heartbeat.cycle_time or 100)),
        ] + ([(8, 1.0 / telemetry_every)] * 3 if telemetry_every else [])

    def check_torque_limit(self, limit: float) -> None:
        if not (0.0 < limit < 3.4e38):
            raise ConfigError(f"torque limit {limit} does not fit a float32 Input_Torque")

    def message_name(self, arbitration_id: int) -> str:
        return self.db.names.get(arbitration_id) or super().message_name(arbitration_id)
