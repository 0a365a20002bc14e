# drive run --config docs/examples/controller-remote.yaml
# Against `emulator run --config docs/examples/emulator.yaml` in another shell.
bus:
  interface: remote
  channel: ws://127.0.0.1:54701/
duration_s: 20
controller:
  k1: 7.0
log:
  file: runs/remote.blf
