# emulator run --config docs/examples/emulator-odrive-0.6.yaml
# An ODrive axis of the 0.6 line, node 0, for docs/examples/controller-odrive-0.6.yaml.
# It starts in IDLE, as a drive does after power-up; the controller's start-up takes it to
# CLOSED_LOOP_CONTROL. Its watchdog, like the firmware's, is fed by any frame to the axis.
bus: {interface: virtual, channel: friction-drive}
serve: {host: 127.0.0.1, port: 29536}   # the controller joins with -i socketcand -c socketcand://127.0.0.1:29536/emulator
profile: odrive
firmware: "0.6"
node_id: 0
# The motor: a D5065-class outrunner with its hub (ODrive's own motor kit): rotor and hub
# 2e-4 kg m^2, 0.01 N m of Coulomb friction, 1e-4 N m s/rad viscous, as the controller
# file states them.
plant: coulomb
inertia: 0.0002                  # kg m^2
coulomb: {viscous: 0.0001, coulomb: 0.01, vartheta: 100.0}
initial_position: 0.0
initial_velocity: 0.0
encoder_bits: 16
rate_hz: 1000
mode: realtime
torque_limit: 1.0             # N m
watchdog_ms: 100.0            # the axis's watchdog_timeout
status_every: 100             # heartbeat_msg_rate_ms and torques_msg_rate_ms at 1 kHz
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (else a note), as the controller: the
                         # drive it plays is not starved by the other programs either
