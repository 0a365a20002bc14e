"""The emulator's bus: the in-process one (interface: emulator), the served one (a CAN-like
hub), and its servers (socketcand, python-can-remote's WebSocket protocol)."""
