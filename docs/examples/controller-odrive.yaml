# drive run --config docs/examples/controller-odrive.yaml
# A real ODrive axis, firmware 0.5.6 (ODrive v3), on SocketCAN can0 (CAN Simple at
# 1 Mbit/s), node id 0; docs/examples/controller-odrive-0.6.yaml is the 0.6 line's.
# Against the emulator instead:
#   emulator run --config docs/examples/emulator-odrive.yaml     (one shell)
#   drive run --config docs/examples/controller-odrive.yaml -i socketcand -c socketcand://127.0.0.1:29536/emulator
#
# A factory-default ODrive 0.5.6 does not run this loop. In odrivetool, once:
#   odrv0.can.config.baud_rate = 1000000                # the default is 250000
#   odrv0.axis0.config.can.node_id = 0
#   odrv0.axis0.config.can.encoder_rate_ms = 1          # one Get_Encoder_Estimates per tick
#   odrv0.axis0.config.can.heartbeat_rate_ms = 100      # the state the loop supervises
#   odrv0.axis0.motor.config.torque_constant = <Kt of your motor, N m / A>
#   odrv0.axis0.requested_state = AXIS_STATE_FULL_CALIBRATION_SEQUENCE   # motor detached
#   odrv0.axis0.motor.config.pre_calibrated = True
#   odrv0.axis0.encoder.config.pre_calibrated = True
#   odrv0.axis0.controller.config.control_mode = CONTROL_MODE_TORQUE_CONTROL
#   odrv0.axis0.controller.config.input_mode = INPUT_MODE_PASSTHROUGH
#   odrv0.axis0.controller.config.enable_torque_mode_vel_limit = False
#       # default True: with vel_limit 2 and vel_gain 1/6 it clamps torque near 0.33 N m at
#       # rest, silently
#   odrv0.axis0.config.enable_watchdog = True
#   odrv0.axis0.config.watchdog_timeout = 0.1           # s without a frame to the axis: IDLE
#   odrv0.save_configuration()
# The loop then sends Set_Controller_Mode (torque, passthrough), a zero torque and
# CLOSED_LOOP_CONTROL, with the frame lengths of the official DBC of 0.5.6, and a zero
# torque every tick until the heartbeat says closed loop (the watchdog runs meanwhile); any
# axis state other than CLOSED_LOOP_CONTROL during the run stops it. 0.5.6 latches its
# watchdog in IDLE whenever no controller talks to it: the start-up clears that error
# alone; any other takes drive clear-fault, or clear_faults: true.
# The drive's vel_limit (2 turn/s from the factory) is odrive.vel_limit below: the envelope
# keeps under 0.9 of it, since beyond it the drive disarms (OVERSPEED, on by default).
profile: odrive
firmware: "0.5.6"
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
log: {file: runs/odrive-0.5.6.blf}
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
