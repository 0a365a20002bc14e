"""The drive profiles by name: the one module that imports every protocol's profile.

:mod:`drive.protocol.profile` holds what they share and imports none of them, so the
protocol modules import it without a circle.
"""

from __future__ import annotations

from dataclasses import dataclass

from drive.errors import ConfigError
from drive.protocol.cia402 import CiA402Profile
from drive.protocol.codec import Codec
from drive.protocol.odrive import ODriveProfile, odrive_dbc
from drive.protocol.profile import BuiltinProfile, DriveProfile

PROFILES = ("builtin", "odrive", "cia402")


@dataclass(frozen=True)
class ProfileOptions:
    """What the profiles take from the settings; each reads the fields of its protocol."""

    node_id: int = 0
    encoder_bits: int = 16
    hold: int = 2  # builtin: the drive's command freshness, in samples
    firmware: str = "0.6"  # odrive: the firmware line
    rated_torque: float | None = None  # cia402: 0x6076 in N m (None: read from the drive)
    rate_hz: float = 1000.0  # cia402: the SYNC rate; odrive: the rate of its positions
    fault_reset_s: float = 0.4  # cia402: drive time given to each fault reset
    fault_reset_tries: int = 3
    wall_time: bool = True  # odrive: the drive's samples pass at the wall clock's pace (not lockstep)


def make_profile(name: str, codec: Codec, options: ProfileOptions) -> DriveProfile:
    """The profile ``name``; ``codec`` is the built-in DBC's."""
    o = options
    if name == "builtin":
        return BuiltinProfile(codec, o.encoder_bits, o.hold)
    if name == "odrive":
        return ODriveProfile(o.node_id, odrive_dbc(o.firmware), 1.0 / o.rate_hz, o.wall_time)
    if name == "cia402":
        return CiA402Profile(
            o.node_id, o.rated_torque, o.encoder_bits, o.rate_hz, o.fault_reset_s, o.fault_reset_tries
        )
    raise ConfigError(f"unknown drive profile {name!r}; expected {', '.join(PROFILES)}")
