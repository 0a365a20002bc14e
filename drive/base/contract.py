"""What the controller and the emulated drive must agree on, defined once: the drive's
profile and its options, its DBC, its rate, encoder and command freshness.

:class:`DriveLink` holds those fields with one range table; ``DriveSettings`` (``drive
run``) and ``EmulatorSettings`` (``emulator run``) are both one, each adding its own side.
A range is checked by the loader with the file and the key in the message, and again by
:func:`check_ranges` when settings are built in Python: the same table either way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from drive.configfile import out_of_range
from drive.errors import ConfigError
from drive.protocol.codec import Roles

Profile = Literal["builtin", "odrive", "cia402"]
Firmware = Literal["0.5.6", "0.6"]


def check_ranges(settings: Any) -> None:
    """Every field of ``settings`` named in its ``RANGES`` within its range, as the loader
    checks a file (the same rule: :func:`drive.configfile.out_of_range`)."""
    said = out_of_range(getattr(settings, "RANGES", {}), vars(settings))
    if said is not None:
        raise ConfigError(said)


@dataclass(frozen=True)
class DriveLink:
    """The drive both programs speak to, or play."""

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "node_id": (0, 127),
        "rated_torque": (1e-06, 1000000.0),
        "rate_hz": (1.0, 20000.0),
        "encoder_bits": (1, 31),
        "command_hold_samples": (1, 14),
        "duration_s": (0.001, 10000000.0),
    }

    dbc: str | None = None
    roles: Roles = field(default_factory=Roles)
    profile: Profile = "builtin"
    node_id: int = 0  # the drive's node id, where the profile has one (ODrive, CiA 402)
    firmware: Firmware = "0.6"  # the ODrive's firmware line (profile odrive)
    rate_hz: float = 1000.0  # the drive's samples a second
    encoder_bits: int = 16  # counts per revolution, 2**bits
    command_hold_samples: int = 2  # the built-in drive applies a command over this many samples at most

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def dt(self) -> float:
        """The sample time, s."""
        return 1.0 / self.rate_hz
