# drive run --config docs/examples/controller-odrive.yaml
# A real ODrive axis on SocketCAN can0 (CAN Simple, 1 Mbit/s), node id 0.
# On the ODrive (odrivetool), beforehand:
#   odrv0.axis0.config.can.node_id = 0
#   odrv0.axis0.config.can.encoder_rate_ms = 1      # one Get_Encoder_Estimates per tick
#   odrv0.axis0.config.can.heartbeat_rate_ms = 100
#   odrv0.axis0.config.enable_watchdog = True; odrv0.axis0.config.watchdog_timeout = 0.1
#   odrv0.axis0.motor.config.torque_constant = <Kt of your motor>
profile: odrive
node_id: 0
bus: {interface: socketcan, channel: can0, bitrate: 1000000}
rate_hz: 1000
clock: drive               # one tick per Get_Encoder_Estimates frame
telemetry_every: 0         # telemetry ids 0x200-0x202 are ODrive node 16's: keep them off the bus
duration_s: 20
controller:
  k1: 7.0
  inertia: 0.0005          # kg m^2 of rotor and load
  torque_limit: 1.0        # N m
reference: {type: sine, params: {amplitude: 1.0, frequency: 0.2}}
log: {file: runs/odrive.blf}
