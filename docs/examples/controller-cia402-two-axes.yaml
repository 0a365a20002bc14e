# drive run --config docs/examples/controller-cia402-two-axes.yaml
# Two CiA 402 drives (nodes 1 and 2) in cyclic synchronous torque on can0, 1 Mbit/s.
# Each drive's PDO mapping must match dbc/cia402_cst.dbc (set it once with the vendor's
# tool or CANopen SDOs): RPDO1 = 0x6040, 0x6071, 0x6060; TPDO1 = 0x6041, 0x6064, 0x6077;
# both synchronous (transmission type 1). 0x6076 (rated torque) is given below.
profile: cia402
rated_torque: 2.0          # N m, the drives' 0x6076
encoder_bits: 17           # increments per revolution of 0x6064 = 2**17
bus: {interface: socketcan, channel: can0, bitrate: 1000000}
rate_hz: 1000
clock: local               # the controller produces SYNC: it ticks on its own deadlines
telemetry_every: 0
duration_s: 20
axes:
  - node_id: 1
    controller: {k1: 7.0, inertia: 0.0004, torque_limit: 1.5}
    reference: {type: sine, params: {amplitude: 1.0, frequency: 0.2}}
  - node_id: 2
    controller: {k1: 3.0, inertia: 0.0010, torque_limit: 1.5}
    reference: {type: chirp}
log: {file: runs/cia402.blf}
