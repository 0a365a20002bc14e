# drive run --config docs/examples/controller-can0.yaml
# A real drive that speaks dbc/drive.dbc on SocketCAN can0 at 1 Mbit/s.
bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000
rate_hz: 1000
clock: drive            # one tick per encoder feedback frame; "local": fixed-rate deadlines
encoder_bits: 16        # counts per revolution = 2**16
duration_s: 30          # null: until SIGINT or SIGTERM
controller:
  k1: 7.0
  vartheta: 100.0
  alpha1: 100.0
  alpha2: 100.0         # or poles: [-10.0, -98.0]
  inertia: 1.0          # kg m^2; the command is J u
  torque_limit: 10.0    # N m
  initial: estimates    # start from the estimates below ("paper": integral states zero)
  initial_theta1: 0.0
  initial_theta2: 0.0
reference:
  type: sine
  params: {amplitude: 0.5, frequency: 0.2}
telemetry_every: 10     # telemetry frames every 10 ticks (0: off)
feedback_timeout_ticks: 50
log:
  file: runs/can0.blf   # suffix picks the format: .blf .asc .log .csv .mf4
  max_bytes: 50000000   # rotate at 50 MB (0: never)
realtime:
  gc_freeze: true
  fifo_priority: 80     # SCHED_FIFO where permitted (root or CAP_SYS_NICE)
  cpu: 1
