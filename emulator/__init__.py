"""Drive emulator: friction plants, the drive node on a CAN bus, the offline closed loop."""
