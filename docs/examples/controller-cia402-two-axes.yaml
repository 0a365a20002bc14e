# drive run --config docs/examples/controller-cia402-two-axes.yaml
# Two CiA 402 drives (nodes 1 and 2) in cyclic synchronous torque on can0, 1 Mbit/s.
# Against the emulator instead:
#   emulator run --config docs/examples/emulator-cia402-two-axes.yaml     (one shell)
#   drive run --config docs/examples/controller-cia402-two-axes.yaml -i socketcand -c socketcand://127.0.0.1:29536/emulator
#
# Needs python-canopen: pip install 'friction-drive[cia402]'. Before the first SYNC the
# controller sets each drive up by SDO from its factory state: NMT pre-operational; RPDO1
# mapped to 0x6040, 0x6071, 0x6060 and TPDO1 to 0x6041, 0x6064, 0x6077, both synchronous
# (or, with cia402.pdo_mapping: check, only checked); 0x1006 and 0x60C2 from rate_hz;
# 0x6060 = 10 with 0x6061 read back; 0x6076 read (the rated torque that scales 0x6071 and
# 0x6077); 0x608F checked against encoder_bits; 0x1017 set; then NMT start. Give the EDS
# of your drive; the default is the generic one the emulator plays (dbc/cia402_cst.eds).
profile: cia402
encoder_bits: 17           # increments per revolution of 0x6064 = 2**17 (0x608F must agree)
bus: {interface: socketcan, channel: can0, bitrate: 1000000}
# The SYNC period, 0x1006 = 2000 µs, 0x60C2 = 2 × 10^-3 s. 500 Hz, not 1 kHz: two axes of
# cyclic synchronous torque at 1 kHz (a SYNC, two RPDOs, two TPDOs a period) take 59 % of a
# 1 Mbit/s bus, 30 % at 500 Hz; and over the emulator's socketcand server the round trip
# from a SYNC to the RPDOs that answer it did not reliably fit the 0.8 ms window (0x1007)
# of a 1 ms period: the drive discarded the late ones and, in 3 of 12 runs of 1 s, faulted
# on its RPDO timeout.
rate_hz: 500
clock: local               # the controller produces SYNC: it ticks on its own deadlines
telemetry_every: 0
duration_s: 20
clear_faults: false        # true: reset a fault the drives latched before this run
cia402:
  eds: null                # your drive's EDS file
  pdo_mapping: write       # or check: refuse a drive whose mapping is not the loop's
  heartbeat_ms: 100        # 0x1017; a drive silent for 150 ms is lost
  fault_reset_s: 0.4       # drive time given to each fault reset
  fault_reset_tries: 3
# Each axis's gains as drive/core/laws.py's axis_bandwidth gives them at 500 Hz for a drive
# that takes a command at the next SYNC (a sample late): w (1 + 1) h = 0.3, w = 75 rad/s;
# the encoder allows more. The initial estimates are the motors' (viscous and Coulomb / J).
axes:
  - node_id: 1             # a 200 W servo with a light load
    controller: {bandwidth: 75.0, k1: 75.0, inertia: 0.0004, torque_limit: 1.5,
                 initial: estimates, initial_theta1: 0.5, initial_theta2: 50.0}
    reference: {type: sine, params: {amplitude: 1.0, frequency: 0.2}}
  - node_id: 2             # a 400 W servo with a heavier load
    controller: {bandwidth: 75.0, k1: 75.0, inertia: 0.0010, torque_limit: 1.5,
                 initial: estimates, initial_theta1: 0.5, initial_theta2: 30.0}
    reference: {type: chirp}
log: {file: runs/cia402.blf}
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (root or CAP_SYS_NICE; else a note): a
                         # loaded machine does not starve the loop
