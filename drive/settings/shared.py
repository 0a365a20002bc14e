"""What the controller and the emulated drive must agree on, defined once: the drive's
profile and its options, its DBC, its rate, encoder and command freshness.

:class:`SharedDriveSettings` holds those fields with one range table; ``DriveSettings``
(``drive run``) and ``EmulatorSettings`` (``emulator run``) both extend it, each with
its own side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar, Literal

from drive.errors import ConfigError
from drive.protocol.codec import DEFAULT_DBC, Codec, Roles
from drive.protocol.profiles import cia402, mit, odrive
from drive.settings.schema import Checked, FieldError, Ranges

Profile = Literal["builtin", "odrive", "cia402", "mit", "moteus"]
Firmware = Literal["0.5.6", "0.6"]


@dataclass(frozen=True)
class SharedDriveSettings(Checked):
    """The drive both programs speak to, or play."""

    RANGES: ClassVar[Ranges] = {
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

    @property
    def dt(self) -> float:
        """The sample time, s."""
        return 1.0 / self.rate_hz

    @cached_property
    def codec(self) -> Codec:
        """The built-in DBC's codec (``dbc``, else the shipped one) with these roles, built once."""
        return Codec(self.dbc or DEFAULT_DBC, self.roles)


# the node ids each profile can address (the built-in drive has fixed ids: any is taken)
NODE_IDS = {"odrive": odrive.NODE_IDS, "cia402": cia402.NODE_IDS, "mit": mit.NODE_IDS, "moteus": (1, 127)}


@dataclass(frozen=True)
class MoteusSettings(Checked):
    """The ids of a moteus (``moteus:``, profile moteus): the source id the controller sends
    from, and the 13-bit prefix of every id (moteus's ``can_prefix``)."""

    RANGES: ClassVar[Ranges] = {"source_id": (0, 127), "prefix": (0, 0x1FFF)}

    source_id: int = 0
    prefix: int = 0


@dataclass(frozen=True)
class MitSettings(Checked):
    """An MIT-mode motor's ranges and ids (``mit:``, profile mit): a named preset, each
    range given over it; without a preset, p_max, v_max and t_max must all be given."""

    RANGES: ClassVar[Ranges] = {
        "p_max": (1e-3, 1e6),
        "v_max": (1e-3, 1e6),
        "t_max": (1e-3, 1e6),
        "kp_max": (1e-3, 1e6),
        "kd_max": (1e-3, 1e6),
        "reply_id": (0, 0x7FF),
    }

    preset: Literal["ak10-9", "ak60-6", "ak70-10", "ak80-6", "ak80-9"] | None = None
    p_max: float | None = None  # rad: positions over [-p_max, p_max]
    v_max: float | None = None  # rad/s
    t_max: float | None = None  # N m
    kp_max: float | None = None  # N m/rad (500 on every preset)
    kd_max: float | None = None  # N m s/rad (5 on every preset)
    reply_id: int = 0  # the master id the motor replies on
    set_zero: bool = False  # set the motor's zero where it stands, before entering motor mode

    def ranges(self) -> mit.MitRanges:
        """The motor's ranges: the preset's, each one given over it."""
        base = mit.PRESETS[self.preset] if self.preset is not None else None
        given = {k: getattr(self, k) for k in mit.MitRanges._fields if getattr(self, k) is not None}
        if base is None:
            missing = [k for k in ("p_max", "v_max", "t_max") if k not in given]
            if missing:
                raise FieldError(
                    "mit",
                    f"expected a preset ({', '.join(mit.PRESETS)}) or {', '.join(missing)}",
                )
            return mit.MitRanges(**given)
        return base._replace(**given)

    def codec(self, node_id: int) -> mit.MitCodec:
        try:
            return mit.MitCodec(node_id, self.ranges(), self.reply_id)
        except FieldError:
            raise
        except ConfigError as exc:
            raise FieldError("mit", str(exc)) from None


def check_mit(profile: str, settings: MitSettings, node_ids: list[int]) -> None:
    """Profile mit: the motor's ranges known, and no motor replying on its own id."""
    if profile == "mit":
        for node_id in node_ids:
            settings.codec(node_id)


def check_node_id(profile: str, node_id: int, key: str = "node_id", firmware: str = "0.6") -> None:
    if profile in NODE_IDS:
        low, high = NODE_IDS[profile]
        if not low <= node_id <= high:
            raise FieldError(
                key, f"expected a number from {low} to {high} for profile {profile}, got {node_id}"
            )
    if profile == "odrive" and firmware != "0.5.6" and node_id == odrive.UNADDRESSED:
        raise FieldError(
            key,
            f"{node_id} is the id of an axis with no node id on ODrive firmware {firmware} (address "
            f"discovery): expected 0 to {odrive.UNADDRESSED - 1}",
        )


def check_node_ids(profile: str, node_ids: list[int], what: str = "axes", firmware: str = "0.6") -> None:
    """Several axes on one bus need distinct node ids, and a profile that has them."""
    for i, node_id in enumerate(node_ids):
        check_node_id(profile, node_id, f"axes[{i}].node_id", firmware)
    if not node_ids or len(set(node_ids)) != len(node_ids):
        raise FieldError("axes", f"expected distinct node ids, got {node_ids}")
    if profile == "builtin" and len(node_ids) > 1:
        raise FieldError(
            "axes",
            f"the builtin profile has fixed ids; several {what} need profile odrive, cia402, mit or moteus",
        )
