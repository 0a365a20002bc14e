"""The drive's states, fault codes and requests as the loop and the built-in DBC name them.

Each member is its text: the built-in DBC's value tables (``DriveState``, ``FaultCode``,
``ControlCommand``), which a test holds these to, decode to the members, and a summary's
JSON says their names.
"""

from __future__ import annotations

from enum import Enum


class TextEnum(str, Enum):
    """An enum whose members are their text: equal to it, printed as it (``enum.StrEnum``
    from Python 3.11 on)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class DriveState(TextEnum):
    """The drive's state as the loop sees it, whatever the protocol calls it; equal to the
    names of the built-in DBC's ``DriveState`` table."""

    DISABLED = "Disabled"
    ENABLED = "Enabled"
    FAULT = "Fault"


class FaultCode(TextEnum):
    """Why the emulated (or built-in) drive faulted: the names of the built-in DBC's
    ``FaultCode`` table, which a test holds them to."""

    NONE = "None"
    WATCHDOG = "Watchdog"
    EMERGENCY_STOP = "EmergencyStop"
    INVALID_COMMAND = "InvalidCommand"
    POSITION_OVERFLOW = "PositionOverflow"
    INJECTED = "Injected"
    COMMAND_INTEGRITY = "CommandIntegrity"
    SECOND_SENDER = "SecondSender"
    OVERSPEED = "Overspeed"  # faster than the drive's own speed limit allows (ODrive)
    HEARTBEAT_LOST = "HeartbeatLost"  # the controller's heartbeat fell silent (CiA 402's 0x1016)
    SYNC_LOST = "SyncLost"  # the SYNC fell silent (CiA 402)


class ControlCommand(TextEnum):
    """What the controller asks of the built-in drive: the built-in DBC's ``ControlCommand`` table."""

    NONE = "None"
    ENABLE = "Enable"
    DISABLE = "Disable"
    CLEAR_FAULT = "ClearFault"
    EMERGENCY_STOP = "EmergencyStop"
