"""I/O at the edges: bus, clock, traffic log, the control loop. Nothing here is numerical."""
