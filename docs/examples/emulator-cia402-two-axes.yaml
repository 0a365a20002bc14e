# emulator run --config docs/examples/emulator-cia402-two-axes.yaml
# Two CiA 402 drives, nodes 1 and 2, for docs/examples/controller-cia402-two-axes.yaml.
# Each is a python-canopen LocalNode built from dbc/cia402_cst.eds, in its factory state:
# pre-operational, its PDOs mapped otherwise than the loop needs, heartbeat off. SYNC is its
# clock. The quirks of real drives can be switched on under cia402:.
bus: {interface: virtual, channel: friction-drive}
serve: {host: 127.0.0.1, port: 29536}   # the controller joins with -i socketcand -c socketcand://127.0.0.1:29536/emulator
profile: cia402
rated_torque: 2.0             # N m, 0x6076 (2000 mN m)
encoder_bits: 17              # 0x608F: 131072 increments per revolution
rate_hz: 500                  # 0x1006 = 2000 us: the controller file says why
torque_limit: 1.5
watchdog_ms: 100.0
cia402:
  eds: null                   # the generic CST drive
  start_in_fault: false       # as after a power cycle with an error latched
  statusword_lag: 0           # SYNCs by which TPDO1's statusword lags the state
  refuse_cst: false           # takes 0x6060 = 10 but stays in its old mode
  # SYNC periods with no SYNC before it faults (EMCY 0x8100). A real drive's is CANopenNode's
  # 1.5 (the default); on a shared host running a test suite beside it, a 3 ms hold-up of
  # the controller faulted node 2, so the example watches for 50 ms, half its watchdog
  sync_watch_periods: 25
# Two small servo axes, as the controller file states them: node 1 a 200 W servo with a
# light load (4e-4 kg m^2, LuGre friction: 0.02 N m Coulomb, 0.03 N m stiction), node 2 a
# 400 W servo with a heavier one (1e-3 kg m^2, 0.03 N m Coulomb, 5e-4 N m s/rad viscous).
axes:
  - node_id: 1
    plant: lugre
    inertia: 0.0004
    lugre: {sigma0: 100.0, sigma1: 0.2, sigma2: 0.0002, fc: 0.02, fs: 0.03, vs: 0.01}
    initial_position: 0.1
    initial_velocity: 0.5
  - node_id: 2
    plant: coulomb
    inertia: 0.001
    coulomb: {viscous: 0.0005, coulomb: 0.03, vartheta: 100.0}
    initial_position: 0.98      # 0.02 rad short of the chirp's start, r(0) = 1 rad: 0.34 N m at
                                # these gains, unsaturated (from 0, a 1 rad step saturates it)
    initial_velocity: 0.0
realtime:
  fifo_priority: 40      # SCHED_FIFO where permitted (else a note), as the controller: the
                         # drive it plays is not starved by the other programs either
