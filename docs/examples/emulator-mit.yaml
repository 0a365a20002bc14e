# emulator run --config docs/examples/emulator-mit.yaml
# A CubeMars AK80-9 in MIT mode (motor id 1, replies on the master id 0), driving a small
# arm, for docs/examples/controller-mit.yaml: 0.005 kg m^2 at the output, 0.15 N m of
# Coulomb friction and 0.01 N m s/rad of viscous, no gravity (a horizontal link). It replies
# at once to each frame it takes, with CubeMars's 8-byte reply (temperature, error code).
bus: {interface: virtual, channel: friction-drive}
serve: {host: 127.0.0.1, port: 29536}   # the controller joins with -i socketcand -c socketcand://127.0.0.1:29536/emulator
profile: mit
node_id: 1
mit:
  preset: ak80-9          # P ±12.5 rad, V ±50 rad/s, T ±18 N m (CubeMars's manual V1.0.18, p. 63)
  reply_id: 0
  reply_length: 8         # + temperature + 40 and error code; 6: the V1/V2 firmware's, 7: Katz's
  fault_code: 2           # the error code its reply carries in fault (2: over-current)
  zero_silence_ms: 1000   # after set zero: writing flash, no frame taken or answered
plant: coulomb
inertia: 0.005            # kg m^2 at the output
coulomb: {viscous: 0.01, coulomb: 0.15, vartheta: 100.0}
initial_position: 0.0
initial_velocity: 0.0
encoder_bits: 16          # the motor's own; the reply's 16-bit code over ±12.5 rad is coarser
rate_hz: 1000
mode: realtime
torque_limit: 18.0        # N m
watchdog_ms: 100.0
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (else a note), as the controller: the
                         # drive it plays is not starved by the other programs either
