"""The emulated drive: its state machine, watchdog and encoder (node), the command gate,
fault injection, and the drive's side of each protocol."""
