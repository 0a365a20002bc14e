# drive run --config docs/examples/controller-socketcand.yaml
# Against `emulator run --config docs/examples/emulator.yaml` in another shell: the
# emulator serves its bus over socketcand, and python-can's own socketcand interface joins it.
bus:
  interface: socketcand
  channel: socketcand://127.0.0.1:29536/emulator   # host, port and channel in one
duration_s: 20
controller:
  k1: 7.0
  inertia: 1.0           # kg m^2: the emulated motor's (docs/examples/emulator.yaml plays the paper's)
  torque_limit: 100.0    # N m: as the emulated drive's own limit
log:
  file: runs/socketcand.blf
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
