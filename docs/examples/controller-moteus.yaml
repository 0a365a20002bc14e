# drive run --config docs/examples/controller-moteus.yaml
# An mjbots moteus (id 1) on a CAN FD adapter at can0, 1 Mbit/s nominal, 5 Mbit/s data.
# Against the emulator instead:
#   emulator run --config docs/examples/emulator-moteus.yaml     (one shell)
#   drive run --config docs/examples/controller-moteus.yaml -i remote -c ws://127.0.0.1:29536/emulator
#
# Needs mjbots's moteus package: pip install 'friction-drive[moteus]' (and for the
# emulator's bus, python-can-remote). Set first, with moteus_tool: the calibration
# (moteus_tool --calibrate), servo.max_current_A, servo.default_timeout_s (0.1 by
# default: a watchdog the loop feeds every tick) and servopos.position_min/max. The loop
# sends, with mjbots's package, a position-mode command each tick: position unset (NaN),
# velocity 0, kp_scale = kd_scale = 0 and the torque as feedforward, with a query of mode,
# position, velocity, torque, voltage, temperature and fault. A tick whose reply has not
# come sends a query alone. Every stop ends in a stop (mode 0). A fault from before is
# cleared, with clear_faults: true, by a stop, as moteus.Controller.set_stop clears it.
profile: moteus
node_id: 1
moteus: {source_id: 0, prefix: 0}
bus: {interface: socketcan, channel: can0, fd: true, bitrate: 1000000, data_bitrate: 5000000}
encoder_bits: 14            # a moteus r4's onboard AS5047, as the counts it reports
rate_hz: 500                # a command and its reply within each period, through a USB adapter
clock: local                # the drive replies to each frame at once: the loop keeps the time
duration_s: 20
controller:
  bandwidth: 93.0           # rad/s: its 14-bit encoder limits it (drive/core/laws.py, axis_bandwidth)
  k1: 93.0
  inertia: 0.002            # kg m^2 at the output (drive commission measures it)
  torque_limit: 1.0         # N m
reference: {type: sine, params: {amplitude: 1.0, frequency: 0.5}}
log: {file: runs/moteus.blf}
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
