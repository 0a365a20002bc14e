# drive run --config docs/examples/controller-odrive-0.6.yaml
# A real ODrive axis, firmware 0.6 (ODrive Pro, S1, Micro), on SocketCAN can0 (CAN Simple
# at 1 Mbit/s), node id 0.  Against the emulator instead:
#   emulator run --config docs/examples/emulator-odrive-0.6.yaml     (one shell)
#   drive run --config docs/examples/controller-odrive-0.6.yaml -i socketcand -c socketcand://127.0.0.1:29536/emulator
#
# A factory-default ODrive does not run this loop. In odrivetool (0.6 names), once:
#   odrv0.can.config.baud_rate = 1000000                 # the factory setting is 250000
#   odrv0.axis0.config.can.node_id = 0
#   odrv0.axis0.config.can.encoder_msg_rate_ms = 1       # one Get_Encoder_Estimates per tick
#   odrv0.axis0.config.can.heartbeat_msg_rate_ms = 100   # the state the loop supervises
#   odrv0.axis0.config.can.torques_msg_rate_ms = 10      # Get_Torques: the torque the drive used
#       # (0: none, and the loop cannot see the drive clamp or replace its commands)
#   odrv0.axis0.config.motor.torque_constant = <Kt of your motor, N m / A>
#   odrv0.axis0.requested_state = AxisState.FULL_CALIBRATION_SEQUENCE   # motor free to turn
#   odrv0.axis0.controller.config.control_mode = ControlMode.TORQUE_CONTROL
#   odrv0.axis0.controller.config.input_mode = InputMode.PASSTHROUGH
#   odrv0.axis0.controller.config.enable_torque_mode_vel_limit = False
#       # on by default: it limits the torque by vel_limit and vel_gain, silently
#   odrv0.axis0.config.enable_watchdog = True
#   odrv0.axis0.config.watchdog_timeout = 0.1            # s without a frame to the axis: IDLE
#   odrv0.save_configuration()
# The loop then sends Set_Controller_Mode (torque, passthrough), a zero torque and
# CLOSED_LOOP_CONTROL, in the 8-byte frames ODrive defines for the line, and a zero torque
# every tick until the heartbeat says closed loop (the watchdog runs from the request on).
# Any axis state other than CLOSED_LOOP_CONTROL during the run stops it, and so does a
# Get_Torques that is none of the loop's recent commands (another sender). A latched error
# takes drive clear-fault, or clear_faults: true.
# The drive's vel_limit (2 turn/s from the factory) is odrive.vel_limit below: the envelope
# keeps under 0.9 of it, since beyond it the drive disarms (VELOCITY_LIMIT_VIOLATION).
profile: odrive
firmware: "0.6"
node_id: 0
bus: {interface: socketcan, channel: can0, bitrate: 1000000}
rate_hz: 1000
clock: drive               # one tick per Get_Encoder_Estimates frame
odrive: {vel_limit: 2.0}   # turn/s: the drive's controller.config.vel_limit
telemetry_every: 0         # telemetry ids 0x200-0x202 are ODrive node 16's: keep them off the bus
duration_s: 20
controller:               # a D5065-class motor and hub, as drive commission measures and writes it
  bandwidth: 300.0         # rad/s: 0.3 of the rate (drive/core/laws.py, axis_bandwidth)
  k1: 300.0
  inertia: 0.0002          # kg m^2 of rotor and hub
  torque_limit: 1.0        # N m
  initial: estimates
  initial_theta1: 0.5      # viscous / J, 1/s
  initial_theta2: 50.0     # Coulomb / J, rad/s^2
reference: {type: sine, params: {amplitude: 1.0, frequency: 0.5}}   # 3.1 rad/s at its peak
log: {file: runs/odrive-0.6.blf}
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
