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
from drive.protocol.profiles import cia402, mit, mit_presets, odrive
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
NODE_IDS = {
    "odrive": odrive.NODE_IDS,
    "cia402": cia402.NODE_IDS,
    "mit": mit.NODE_IDS,
    "moteus": (1, 126),
}  # moteus: 0x7F broadcasts


@dataclass(frozen=True)
class MoteusSettings(Checked):
    """The ids of a moteus (``moteus:``, profile moteus): the source id the controller sends
    from, and the 13-bit prefix of every id (moteus's ``can_prefix``); what a torque limit
    the drive reports does to the run."""

    RANGES: ClassVar[Ranges] = {"source_id": (0, 126), "prefix": (0, 0x1FFF)}

    source_id: int = 0
    prefix: int = 0
    # the drive cuts the torque at its own limits (velocity, position, power, current,
    # temperature) and says which in position mode: stop the run on it, or count it
    limits: Literal["stop", "count"] = "stop"


@dataclass(frozen=True)
class MitSettings(Checked):
    """An MIT-mode motor's ranges, ids and firmware (``mit:``, profile mit): a named preset
    (:mod:`drive.protocol.profiles.mit_presets`), each key given over it; without a preset,
    p_max, v_max and t_max must all be given."""

    RANGES: ClassVar[Ranges] = {
        "p_max": (1e-3, 1e6),
        "v_max": (1e-3, 1e6),
        "t_max": (1e-3, 1e6),
        "kp_max": (1e-3, 1e6),
        "kd_max": (1e-3, 1e6),
        "reply_id": (0, 0x7FF),
        "temperature_offset": (-255, 255),
        "zero_wait_s": (0.0, 60.0),
        "torque_band": (1e-6, 1e6),
    }

    preset: str | None = None  # a model (and firmware) as its vendor writes it: AK80-6, ak80-9-v2, dm-j4310
    p_max: float | None = None  # rad: positions over [-p_max, p_max]
    v_max: float | None = None  # rad/s
    t_max: float | None = None  # N m
    kp_max: float | None = None  # N m/rad (500 on every preset)
    kd_max: float | None = None  # N m s/rad (5 on every preset)
    # the firmware's family (null: the preset's, else cubemars): what its reply holds
    firmware: Literal["cubemars", "katz", "damiao"] | None = None
    reply_id: int = 0  # the master id the motor replies on
    reply_on: Literal["master", "motor"] = "master"  # motor: firmware that replies on the motor's own id
    # bytes of the reply (null: the preset's, else the family's): 6 the Mini Cheetah's, 7 with
    # the bus voltage (Katz firmware since July 2023), 8 with temperature and error (CubeMars)
    reply_length: Literal[6, 7, 8] | None = None
    temperature_offset: int | None = None  # deg C in the temperature byte (null: CubeMars's 40, else 0)
    set_zero: bool = False  # set the motor's zero where it stands (outside motor mode) before the run
    zero_wait_s: float = 1.5  # s the start-up waits after set zero: the motor writes flash, silent
    torque_band: float | None = None  # N m a reply's torque may stray from the command (null: 5% of t_max)

    def rules(self) -> None:
        if self.preset is not None and mit_presets.preset(self.preset) is None:
            raise FieldError("preset", f"expected {mit_presets.known()}, got {self.preset!r}")

    def model(self) -> mit_presets.Preset | None:
        return None if self.preset is None else mit_presets.preset(self.preset)

    def ranges(self) -> mit.MitRanges:
        """The motor's ranges: the preset's, each one given over it."""
        model = self.model()
        given = {k: getattr(self, k) for k in mit.MitRanges._fields if getattr(self, k) is not None}
        if model is None:
            missing = [k for k in ("p_max", "v_max", "t_max") if k not in given]
            if missing:
                raise FieldError(
                    "mit",
                    f"expected a preset, {mit_presets.known()}, or {', '.join(missing)}",
                )
            return mit.MitRanges(**given)
        return model.ranges._replace(**given)

    def firmware_of(self) -> mit.MitFirmware:
        """What the motor's firmware replies: the keys given, over the preset's, over its family's."""
        model = self.model()
        family = self.firmware or (model.family if model is not None else "cubemars")
        defaults = mit_presets.FAMILIES[family]
        own = model is not None and model.family == family  # the preset's length, for its own family
        length = self.reply_length or (model.reply_length if model is not None and own else None)
        return mit.MitFirmware(
            family,
            length or defaults.reply_length,
            defaults.temperature_offset if self.temperature_offset is None else self.temperature_offset,
            self.reply_on == "motor",
        )

    def codec(self, node_id: int) -> mit.MitCodec:
        try:
            return mit.MitCodec(node_id, self.ranges(), self.reply_id, self.firmware_of())
        except FieldError:
            raise
        except ConfigError as exc:
            raise FieldError("mit", str(exc)) from None


def check_mit(profile: str, settings: MitSettings, node_ids: list[int]) -> None:
    """Profile mit: the motor's ranges known, and no motor replying on its own id unless its
    firmware does (``reply_on: motor``)."""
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
