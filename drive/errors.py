"""The project's exception types; every error the package raises on purpose is one of these."""

from __future__ import annotations


class DriveError(Exception):
    """Root of the project's errors."""


class ConfigError(DriveError, ValueError):
    """A configuration file, key or value is invalid; the message names which."""


class FrameError(DriveError, ValueError):
    """A CAN frame cannot be decoded or fails its end-to-end check.

    ``repeated`` marks a frame refused only for repeating the last one (discarded, not an
    error of the E2E state machine).
    """

    def __init__(self, message: str, repeated: bool = False) -> None:
        super().__init__(message)
        self.repeated = repeated


class BusError(DriveError, ConnectionError):
    """The CAN bus cannot be opened, or failed (its server gone, its interface down)."""


class BusFault(BusError):
    """The bus failed during a run (python-can operation error, server gone, bus-off)."""


class UsageError(DriveError, RuntimeError):
    """The package was called against its contract (a loop run twice, a law given the
    wrong observer, a solver that failed): a bug of the caller's, named."""


class SafetyFault(DriveError):
    """The loop detected a condition that requires a safe stop."""


class AnotherSender(SafetyFault):
    """A second sender is on the bus: a frame on an id this controller sends, or frames
    interleaved with a stream it receives (two counters on one stream)."""


class ForeignSender(AnotherSender):
    """A frame on an id this controller sends came from the bus: another sender is on it."""
