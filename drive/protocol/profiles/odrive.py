"""ODrive CAN Simple as a drive profile, one DBC per firmware line: the one description
both the controller's profile and the emulated ODrive use.

``dbc/odrive_cansimple_0.5.6.dbc`` and ``dbc/odrive_cansimple.dbc`` (0.6) hold the frames
and the value tables (axis states, axis error bits, modes), each checked against ODrive
Robotics' own definitions of its line (``tests/data``).  Ids are ``node_id << 5 |
cmd_id``; the DBCs hold node 0 (0.6 keeps node 63 for the unaddressed).  Start-up:
Set_Controller_Mode (torque control, passthrough), a zero torque, and Set_Axis_State
CLOSED_LOOP_CONTROL, then a zero torque every period until the Heartbeat, which the drive
sends on its own timer, reports that state with no axis error: any frame to the axis feeds
its watchdog, which 0.5.6 runs in every state and 0.6 from closed loop on.  Any other state
during the run stops it.  A latched axis error is cleared by Clear_Errors (``drive
clear-fault``, ``clear_faults``), but for 0.5.6's watchdog that expired in IDLE while no
controller talked to the axis: the start-up clears it, then asks for closed loop again.
Each tick sends Set_Input_Torque (float32 N m), which also feeds the axis watchdog.
Shutdown: zero torque, then IDLE.  Position: Get_Encoder_Estimates, float32 revolutions,
sent on the drive's own clock with no sample count: each is placed at its sample by the
stream's cadence, from its receive timestamp (:class:`drive.protocol.drivetime.Cadence`),
so a lost one counts as a gap.  The 0.6
line's Get_Torques reports the torque setpoint the drive uses, which the loop holds
against its own commands.  ODrive frames carry no counter and no CRC.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can

from drive.core.units import TWO_PI, float32
from drive.errors import ConfigError, FrameError
from drive.protocol.dbcfile import builtin_dbc
from drive.protocol.drivetime import Cadence
from drive.protocol.layout import Layout
from drive.protocol.nodedb import NodeMessages
from drive.protocol.profile import DriveProfile, Event, Frame, Position, State
from drive.protocol.states import DriveState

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


NODE_IDS: tuple[int, int] = (0, 0x3F)  # the 6 bits of node id in each CAN Simple id
UNADDRESSED = 0x3F  # 0.6: the id of an axis with no node id yet (address discovery)


def check_node_id(node_id: int, firmware: str) -> None:
    """Raise ConfigError where ``node_id`` is not an axis's on ``firmware``."""
    low, high = NODE_IDS
    if not low <= node_id <= high:
        raise ConfigError(f"ODrive node_id: expected a number from {low} to {high}, got {node_id}")
    if firmware != "0.5.6" and node_id == UNADDRESSED:
        raise ConfigError(
            f"ODrive node_id {UNADDRESSED}: firmware {firmware} keeps it for an axis with no node id "
            f"(address discovery): expected a number from {low} to {high - 1}"
        )


class ODriveDatabase(NodeMessages):
    """The CAN Simple messages of one node, with the node's ids."""

    REQUIRED = (
        "Heartbeat",
        "Estop",
        "Set_Axis_State",
        "Get_Encoder_Estimates",
        "Set_Controller_Mode",
        "Set_Input_Torque",
        "Clear_Errors",
    )

    def __init__(self, node_id: int, dbc: str | Path = ODRIVE_DBC) -> None:
        super().__init__(dbc, self.REQUIRED, "ODrive CAN Simple", optional=("Get_Torques",))
        # 0.6's heartbeat carries Procedure_Result; 0.5.6's has none
        self.firmware = (
            "0.6"
            if "Procedure_Result" in {sig.name for sig in self.messages["Heartbeat"].signals}
            else "0.5.6"
        )
        check_node_id(node_id, self.firmware)
        self.node_id = node_id
        self.lenient = True  # the firmware reads the bytes it needs and ignores the length
        self._set_ids({name: (node_id << 5) | m.frame_id for name, m in self.messages.items()})
        # the values the loop uses, by their names in the DBC's tables
        self.closed_loop = self.choice("Set_Axis_State", "Axis_Requested_State", "CLOSED_LOOP_CONTROL")
        self.idle = self.choice("Set_Axis_State", "Axis_Requested_State", "IDLE")
        self.torque_control = self.choice("Set_Controller_Mode", "Control_Mode", "TORQUE_CONTROL")
        self.passthrough = self.choice("Set_Controller_Mode", "Input_Mode", "PASSTHROUGH")
        self.watchdog_error = self.choice("Heartbeat", "Axis_Error", "WATCHDOG_TIMER_EXPIRED")

    def _choices(self, message: str, signal: str) -> dict[Any, Any]:
        return dict(self.messages[message].get_signal_by_name(signal).choices or {})

    def choice(self, message: str, signal: str, name: str) -> int:
        for value, label in self._choices(message, signal).items():
            if str(label) == name:
                return int(value)
        raise ConfigError(f"{self.path}: {message}.{signal} has no value {name!r}")

    def label(self, message: str, signal: str, value: int) -> str:
        return str(self._choices(message, signal).get(value, value))

    def axis_error(self, bits: int) -> str:
        """``bits`` of Heartbeat.Axis_Error with the names the firmware line gives them."""
        names = {int(v): str(n) for v, n in self._choices("Heartbeat", "Axis_Error").items() if int(v)}
        said = [names.get(1 << b, f"bit {b}") for b in range(32) if bits >> b & 1]
        return f"0x{bits:X} ({' | '.join(said)})"


class ODriveProfile(DriveProfile):
    """``period_s``: the period of Get_Encoder_Estimates (the loop's); ``wall_time`` False
    for a lockstep peer, whose frames each count one sample."""

    name = "odrive"
    placed_by_arrival = True
    # its encoder offset calibration finds the direction, swapped motor phases change it
    direction_fix = "rerun the ODrive's encoder offset calibration, or swap two motor phases"

    def __init__(
        self, node_id: int = 0, dbc: str | Path = ODRIVE_DBC, period_s: float = 1e-3, wall_time: bool = True
    ) -> None:
        self.db = ODriveDatabase(node_id, dbc)
        self.cadence = Cadence(period_s, wall_time)
        self._last_estimate = b""
        self._torque_id = self.db.ids["Set_Input_Torque"]
        # the per-tick frames, compiled from the DBC and checked against cantools
        m = self.db.messages
        self._torque = Layout(m["Set_Input_Torque"], ("Input_Torque",))
        self._estimates = Layout(m["Get_Encoder_Estimates"], ("Pos_Estimate", "Vel_Estimate"))
        self._torques = (
            Layout(m["Get_Torques"], ("Torque_Target", "Torque_Estimate")) if "Get_Torques" in m else None
        )
        self._state: DriveState | None = None  # by the last heartbeat
        self._node_id = node_id
        self._starting = False  # between the start-up's frames and closed loop
        self._out: list[Frame] = []
        # an attribute, not a property: the compiled loop reads it as the base class's
        self.answers = False  # frames queued for outbox(): only while starting
        self.torques_seen = 0  # Get_Torques received

    def startup(self) -> list[Frame]:
        db = self.db
        self._state = None
        self._starting = True
        return [
            db.encode(
                "Set_Controller_Mode",
                {"Control_Mode": self.db.torque_control, "Input_Mode": self.db.passthrough},
            ),
            *self.command(0.0, 0),
            self._closed_loop(),
        ]

    def _closed_loop(self) -> Frame:
        return self.db.encode("Set_Axis_State", {"Axis_Requested_State": self.db.closed_loop})

    def feeding(self) -> list[Frame]:
        return self.command(0.0, 0)

    def clear_fault(self) -> list[Frame]:
        # 0.6's Clear_Errors has an Identify byte (1 blinks the LED); 0.5.6's is empty
        return [self.db.encode("Clear_Errors", {s.name: 0 for s in self.db.messages["Clear_Errors"].signals})]

    def outbox(self) -> list[Frame]:
        out, self._out = self._out, []
        self.answers = False
        return out

    def command(self, torque: float, sample: int = 0) -> list[Frame]:
        return [(self._torque_id, self._torque.encode((torque,)))]

    def shutdown(self) -> list[Frame]:
        self._starting = False
        return [
            *self.command(0.0, 0),
            self.db.encode("Set_Axis_State", {"Axis_Requested_State": self.db.idle}),
        ]

    def handle(self, msg: can.Message) -> Event | None:
        name = self.db.names.get(msg.arbitration_id)
        if name == "Get_Encoder_Estimates":
            position = self._estimates.decode(msg.data)[0]
            if not math.isfinite(position):
                raise FrameError(f"Get_Encoder_Estimates: position {position} is not finite")
            return Position(position * TWO_PI, sample=self._place(msg))
        if name == "Heartbeat":
            return self._heartbeat(self.db.decode(name, msg.data))
        if name == "Get_Torques" and self._torques is not None:
            self.torques_seen += 1
            target = self._torques.decode(msg.data)[0]
            if not math.isfinite(target):
                raise FrameError(f"Get_Torques: torque target {target} is not finite")
            # the heartbeat says the state; this says the torque the controller used
            return None if self._state is None else State(self._state, applied_torque=target)
        return None

    def notes(self) -> list[str]:
        if self._torques is None or self.torques_seen:
            return []
        return [
            "no Get_Torques came (off from the factory), so the torque the drive applied was not held "
            f"to the commands: set config.can.torques_msg_rate_ms = 10 on the ODrive axis of node_id "
            f"{self._node_id}"
        ]

    def _heartbeat(self, v: dict[str, Any]) -> State:
        db = self.db
        error, state = int(v["Axis_Error"]), int(v["Axis_State"])
        label = db.label("Heartbeat", "Axis_State", state)
        if error == db.watchdog_error and state == db.idle and self._starting and db.firmware == "0.5.6":
            # 0.5.6 runs its watchdog in IDLE too: it expired while no controller talked to
            # the axis, not while one commanded it; cleared, then closed loop asked again
            if not self._out:
                self._out = [*self.clear_fault(), self._closed_loop()]
                self.answers = True
            self._state = DriveState.DISABLED
            self.waiting_for = "axis state IDLE with WATCHDOG_TIMER_EXPIRED from before (cleared)"
            return State(DriveState.DISABLED, detail=f"axis state {label}, watchdog expired in IDLE")
        if error:
            self._state = DriveState.FAULT
            return State(DriveState.FAULT, f"axis error {db.axis_error(error)}")
        if state == db.closed_loop:
            self._state = DriveState.ENABLED
            self._starting = False
            return State(DriveState.ENABLED)
        self._state = DriveState.DISABLED
        detail = f"axis state {label}"
        result = int(v.get("Procedure_Result", 0))  # 0.6: why the last state request ended
        if result:
            detail += f", procedure result {db.label('Heartbeat', 'Procedure_Result', result)}"
        self.waiting_for = detail
        return State(DriveState.DISABLED, detail=detail)

    def _place(self, msg: can.Message) -> int:
        """The drive sample of a position, by the stream's cadence.  A second frame in one
        sample's slot is dropped, as a repetition is: the one before was late by more than
        the cadence's tolerance and took this one's slot, or it is a repetition (the same
        bytes) or another sender's; the drive's time goes on from the cadence."""
        cadence = self.cadence
        last = cadence.sample
        sample = cadence.place(float(msg.timestamp))
        data = bytes(msg.data)
        if sample == last:
            ms = cadence.period * 1e3
            said = (
                "a repetition"
                if data == self._last_estimate
                else "the one before came late, or another sender's"
            )
            raise FrameError(
                f"Get_Encoder_Estimates: a second frame within one sample ({ms:g} ms) of the drive's "
                f"cadence: {said}",
                True,
            )
        self._last_estimate = data
        return sample

    def commanded(self, msg: can.Message) -> float | None:
        if msg.arbitration_id != self._torque_id:
            return None
        return float(self._torque.decode(msg.data)[0])

    def stops(self, msg: can.Message) -> bool:
        if self.db.names.get(msg.arbitration_id) != "Set_Axis_State":
            return False
        requested = self.db.decode("Set_Axis_State", msg.data)["Axis_Requested_State"]
        return int(requested) != self.db.closed_loop

    def position_rate_advice(self, period_ms: float) -> str:
        line = "encoder_msg_rate_ms" if self._torques is not None else "encoder_rate_ms"  # 0.6, 0.5.6
        return f"set config.can.{line} = {period_ms:g} on the ODrive axis of node_id {self._node_id}"

    def quantize(self, torque: float) -> float:
        return float32(torque)

    def receive_ids(self) -> list[int]:
        ids = self.db.ids
        return [ids[name] for name in ("Heartbeat", "Get_Encoder_Estimates", "Get_Torques") if name in ids]

    def send_ids(self) -> list[int]:
        ids = self.db.ids
        return [
            ids[name]
            for name in ("Estop", "Set_Axis_State", "Set_Controller_Mode", "Set_Input_Torque", "Clear_Errors")
        ]

    def frames_per_tick(self, telemetry_every: int) -> list[tuple[int, float]]:
        m = self.db.messages
        # cycle times are in ms, and so is a 1 kHz tick; good enough for a warning
        cyclic = [m[name] for name in ("Heartbeat", "Get_Torques") if name in m]
        return [
            (m["Set_Input_Torque"].length, 1.0),
            (m["Get_Encoder_Estimates"].length, 1.0),
            *[(c.length, 1.0 / (c.cycle_time or 100)) for c in cyclic],
        ] + ([(8, 1.0 / telemetry_every)] * 3 if telemetry_every else [])

    def check_torque_limit(self, limit: float) -> None:
        if not (0.0 < limit < 3.4e38):
            raise ConfigError(f"torque limit {limit} does not fit a float32 Input_Torque")

    def message_name(self, arbitration_id: int) -> str:
        return self.db.names.get(arbitration_id) or super().message_name(arbitration_id)
