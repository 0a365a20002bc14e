# drive run --config docs/examples/controller-mit.yaml
# A CubeMars AK80-9 in MIT mode on SocketCAN can0 (1 Mbit/s), motor id 1, replies on the
# master id 0. Against the emulator instead:
#   emulator run --config docs/examples/emulator-mit.yaml     (one shell)
#   drive run --config docs/examples/controller-mit.yaml -i socketcand -c socketcand://127.0.0.1:29536/emulator
#
# Set first, with CubeMars's tool (R-Link): the motor in MIT mode, its CAN id 1, the
# master id 0, 1 Mbit/s, and the firmware's own ranges; if they are not the preset's,
# give them (p_max, v_max, t_max, kp_max, kd_max below replace the preset's one by one).
# The loop sends enter motor mode (set_zero: true sends set zero before it, where the axis
# stands), then one torque command a tick: t_ff with kp = kd = 0. A tick whose reply has not
# come polls with enter motor mode again. Every stop sends the code nearest zero torque
# (18/4095 N m off: the protocol has no code for zero) and exit motor mode.
profile: mit
node_id: 1
mit:
  preset: ak80-9          # the model and firmware, as CubeMars writes it (AK80-9; ak80-9-v2 ...)
  reply_id: 0             # the master id it replies on (reply_on: motor, where it replies on its own)
  set_zero: false         # true: leave motor mode, set the zero, wait zero_wait_s (1.5) for its flash
  torque_band: 0.9        # N m a reply's torque may stray from the command held (5 % of T_MAX)
bus: {interface: socketcan, channel: can0, bitrate: 1000000}
rate_hz: 500              # a command and its reply within each period: through a USB adapter
                          # a round trip takes 0.7-1.3 ms, and a reply later than the next
                          # tick is refused (each tick is one sample of the motor's time)
clock: local              # the motor replies to each frame at once: the loop keeps the time
duration_s: 20
controller:
  bandwidth: 84.0        # rad/s: the reply's 16-bit position over ±12.5 rad limits it (axis_bandwidth)
  k1: 84.0
  inertia: 0.005          # kg m^2 at the output (drive commission measures it)
  torque_limit: 2.0       # N m, within the motor's T_MAX of 18
reference: {type: sine, params: {amplitude: 1.0, frequency: 0.5}}
log: {file: runs/mit.blf}
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
