"""An ODrive's side of CAN Simple, either firmware line, as its firmware sources behave
(fw-v0.5.6's ``can_simple.cpp``, ``axis.cpp``, ``controller.cpp``, ``main.cpp``):

- every frame to the axis feeds its watchdog; 0.5.6 checks the watchdog in every state
  (an idle axis no controller talks to latches WATCHDOG_TIMER_EXPIRED), 0.6 from closed
  loop on;
- the heartbeat and Get_Torques go out on their timers only, a new state included;
- in torque control with a vel_limit set, the torque is held within
  ``(+-vel_limit - vel) * vel_gain`` and beyond ``vel_limit_tolerance * vel_limit`` the axis
  disarms (0.5.6: CONTROLLER_FAILED, for the controller's OVERSPEED; 0.6:
  VELOCITY_LIMIT_VIOLATION);
- Set_Input_Torque is kept in any control mode: outside torque control it is the
  feed-forward of the drive's own loop, played as a velocity loop held at zero speed
  (``vel_gain``), so a mode another tool sets shows in Get_Torques' setpoint;
- a remote frame on a Get_* id is answered with that frame;
- Get_Torques reports the torque setpoint the controller used and the torque measured.
"""

from __future__ import annotations

import math

import can

from drive.core.encoder import quantum
from drive.core.units import TWO_PI
from drive.errors import ConfigError, FrameError
from drive.protocol.profile import Frame
from drive.protocol.profiles.odrive import ODriveDatabase, odrive_dbc
from drive.protocol.states import DriveState, FaultCode
from drive.settings.emulator import EmulatorSettings
from emulator.drives.side import Act, Action, DriveSide

# The axis error each of the emulator's faults raises, by the names of either firmware
# line (the first its DBC's Axis_Error table has)
ODRIVE_ERRORS = {
    FaultCode.WATCHDOG: ("WATCHDOG_TIMER_EXPIRED",),
    FaultCode.EMERGENCY_STOP: ("ESTOP_REQUESTED",),
    FaultCode.POSITION_OVERFLOW: ("ENCODER_FAILED", "MISSING_ESTIMATE"),  # 0.5.6, 0.6
    FaultCode.INJECTED: ("CONTROLLER_FAILED", "SYSTEM_LEVEL"),
    FaultCode.COMMAND_INTEGRITY: ("CONTROLLER_FAILED", "SYSTEM_LEVEL"),
    FaultCode.SECOND_SENDER: ("CONTROLLER_FAILED", "SYSTEM_LEVEL"),
    FaultCode.OVERSPEED: ("CONTROLLER_FAILED", "VELOCITY_LIMIT_VIOLATION"),
}


class ODriveSide(DriveSide):
    """An ODrive of either firmware line; with the 0.6 line's Get_Torques, it reports the
    torque it used with each heartbeat."""

    any_frame_feeds_watchdog = True
    status_on_change = False
    own_timers = True

    def __init__(self, settings: EmulatorSettings, encoder_every: int = 1) -> None:
        """``encoder_every``: samples between two Get_Encoder_Estimates (its encoder_msg_rate_ms)."""
        self.db = ODriveDatabase(settings.node_id, odrive_dbc(settings.firmware))
        self.watchdog_always = settings.firmware == "0.5.6"
        self.encoder_every = encoder_every
        self._encoder_sent = -1  # the sample of the last Get_Encoder_Estimates
        self.q = quantum(settings.encoder_bits)
        q = settings.odrive

        def every(ms: float | None) -> int:
            return 0 if ms is None else max(1, round(ms * 1e-3 * settings.rate_hz))

        self.heartbeat_every = every(q.heartbeat_msg_rate_ms)
        self.torques_every = every(q.torques_msg_rate_ms) if "Get_Torques" in self.db.messages else 0
        self.limits = True  # its own loop, outside torque control; vel_limit, where set
        self.limited_speed = q.vel_limit is not None
        self.vel_limit = TWO_PI * (q.vel_limit or 0.0)  # rad/s
        self.vel_gain = q.vel_gain / TWO_PI  # N m/(rad/s)
        self.overspeed_at = q.vel_limit_tolerance * self.vel_limit
        # factory default of both lines: position control, in which Set_Input_Torque is no torque command
        self.control_mode = self.db.choice("Set_Controller_Mode", "Control_Mode", "POSITION_CONTROL")
        self.errors: dict[str, int] = {
            fault: self._error_bit(names) for fault, names in ODRIVE_ERRORS.items()
        }
        self._state: tuple[DriveState, FaultCode, float] = (DriveState.DISABLED, FaultCode.NONE, 0.0)

    def _error_bit(self, names: tuple[str, ...]) -> int:
        for name in names:
            try:
                return self.db.choice("Heartbeat", "Axis_Error", name)
            except ConfigError:
                continue
        raise ConfigError(f"{self.db.path}: Heartbeat.Axis_Error has none of {', '.join(names)}")

    def action(self, msg: can.Message, sample: int) -> Action | None:
        name = self.db.names.get(msg.arbitration_id)
        if name is None or name in ("Heartbeat", "Get_Encoder_Estimates"):
            return None
        v = self.db.decode(name, msg.data)
        if name == "Set_Input_Torque":
            torque = float(v["Input_Torque"])
            if not math.isfinite(torque):
                raise FrameError(f"Set_Input_Torque: {torque} is not finite")
            return Action(Act.TORQUE, torque, None)  # in another mode, its loop's feed-forward
        if name == "Set_Controller_Mode":
            self.control_mode = int(v["Control_Mode"])
            return Action(Act.OTHER, 0.0, None)
        if name == "Set_Axis_State":
            requested = int(v["Axis_Requested_State"])
            if requested == self.db.closed_loop:
                return Action(Act.ENABLE, 0.0, None)
            if requested == self.db.idle:
                return Action(Act.DISABLE, 0.0, None)
            return Action(Act.OTHER, 0.0, None)
        if name == "Clear_Errors":
            return Action(Act.CLEAR_FAULT, 0.0, None)
        if name == "Estop":
            return Action(Act.ESTOP, 0.0, None)
        return Action(Act.OTHER, 0.0, None)

    def limited(self, torque: float, velocity: float, position: float) -> float:
        if self.limited_speed and abs(velocity) > self.overspeed_at:  # in every mode
            self.overspeed = True
            return 0.0
        if self.control_mode != self.db.torque_control:
            # position or velocity control: its own loop, here holding zero speed, with
            # the torque setpoint as feed-forward (controller.cpp)
            return torque - self.vel_gain * velocity
        if not self.limited_speed:
            return torque
        high = (self.vel_limit - velocity) * self.vel_gain
        low = (-self.vel_limit - velocity) * self.vel_gain
        return min(high, max(low, torque))

    def feedback(self, counts: int, velocity: float, applied: float, sample: int, age: int) -> Frame | None:
        if self.encoder_every > 1:  # the firmware's timer: once a period, once a sample at most
            if sample % self.encoder_every or sample == self._encoder_sent:
                return None
            self._encoder_sent = sample
        return self._estimates(counts, velocity)

    def _estimates(self, counts: int, velocity: float) -> Frame:
        return self.db.encode(
            "Get_Encoder_Estimates",
            {"Pos_Estimate": counts * self.q / TWO_PI, "Vel_Estimate": velocity / TWO_PI},
        )

    def status(self, state: DriveState, fault: FaultCode, applied: float, sample: int) -> list[Frame]:
        self._state = (state, fault, applied)
        frames = []
        if sample < 0 or (self.heartbeat_every and sample % self.heartbeat_every == 0):
            frames.append(self._heartbeat())
        if self.torques_every and (sample < 0 or sample % self.torques_every == 0):
            frames.append(self._torques())
        return frames

    def _heartbeat(self) -> Frame:
        state, fault, _ = self._state
        error = 0 if state != DriveState.FAULT else self.errors.get(fault, self.errors[FaultCode.INJECTED])
        axis_state = self.db.closed_loop if state == DriveState.ENABLED else self.db.idle
        heartbeat = self.db.messages["Heartbeat"]
        values = {s.name: 0 for s in heartbeat.signals}  # the flags of either firmware line: clear
        values.update(Axis_Error=error, Axis_State=axis_state)
        return self.db.encode("Heartbeat", values)

    def _torques(self) -> Frame:
        target = self._state[2]
        return self.db.encode("Get_Torques", {"Torque_Target": target, "Torque_Estimate": self.measured})

    def remote(self, arbitration_id: int, counts: int, velocity: float) -> list[Frame]:
        name = self.db.names.get(arbitration_id)
        if name == "Get_Encoder_Estimates":
            return [self._estimates(counts, velocity)]
        if name == "Get_Torques":
            return [self._torques()]
        return []
