# emulator run --config docs/examples/emulator.yaml
bus: {interface: virtual, channel: friction-drive}
serve: {host: 127.0.0.1, port: 29536}   # socketcand server for other processes (-i socketcand -c socketcand://127.0.0.1:29536/emulator)
plant: lugre                  # coulomb | lugre | hydraulic
initial_position: 0.1
initial_velocity: 0.5
encoder_bits: 16
rate_hz: 1000
mode: realtime                # or lockstep: one plant sample per command
transport_delay_samples: 0
torque_limit: 100.0
watchdog_ms: 50.0
status_every: 10
truth: true                   # EmulatorTruth frames (true speed, bristle state)
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (else a note), as the controller: the
                         # drive it plays is not starved by the other programs either
