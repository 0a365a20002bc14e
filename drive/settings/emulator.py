"""The ``emulator run`` settings: the drive it plays, its plant, its faults and how it serves its bus."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar, Literal

from drive.settings.faults import FaultSettings
from drive.settings.loader import load
from drive.settings.plant import PlantFields
from drive.settings.realtime import RealtimeSettings
from drive.settings.schema import Checked, FieldError, Ranges
from drive.settings.shared import MitSettings, SharedDriveSettings, check_mit, check_node_id, check_node_ids
from drive.settings.yamlfile import load_yaml


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine alone (``localhost`` or a loopback address)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ServeSettings(Checked):
    """The socketcand server through which other processes join the emulated drive's bus."""

    RANGES: ClassVar[Ranges] = {
        "port": (0, 65535),
        "max_clients": (1, 1024),
        "queue_bytes": (1024, 16 * 2**20),
        "handshake_s": (0.01, 60.0),
        "bitrate": (10_000, 1_000_000),
        "tx_queue": (1, 100_000),
        "data_bitrate": (10_000, 10_000_000),
    }

    host: str = "127.0.0.1"
    port: int = 29536  # socketcand's own; 0: any free port, the chosen one is printed
    channel: str = "emulator"  # the bus name a client opens
    allow_remote: bool = False  # a host other than loopback exposes an unauthenticated torque bus
    max_clients: int = 16  # one more is refused
    queue_bytes: int = 65536  # bytes queued for a client that does not read, then it is dropped
    handshake_s: float = 2.0  # to open the bus and enter raw mode, from connecting
    bitrate: int = 1_000_000  # bit/s of the served bus: what it carries, frame by frame, lowest id first
    # socketcand (python-can's own interface), or remote: python-can-remote's WebSocket
    # protocol, which carries CAN FD (socketcand's raw mode has no FD frame)
    protocol: Literal["socketcand", "remote"] = "socketcand"
    data_bitrate: int | None = None  # bit/s of a CAN FD bus's data phase; None: a classic bus
    tx_queue: int = 64  # frames a member (a drive, a client) may have waiting for the bus
    # in real time, the drives run in a process of their own (emulator/bus/apart.py): no
    # client's traffic takes their interpreter or CPU from them; false: on threads of this one
    drive_process: bool = True

    def rules(self) -> None:
        """Loopback unless remote serving is asked for; a channel name the protocol can carry."""
        if not is_loopback(self.host) and not self.allow_remote:
            raise FieldError(
                "host",
                f"{self.host} is not a loopback address (it exposes the torque bus); "
                "allow_remote: true to serve it",
            )
        if not self.channel or any(c.isspace() or c in "<>/" for c in self.channel):
            raise FieldError("channel", f"expected a name without spaces or '<>/', got {self.channel!r}")
        if self.data_bitrate is not None and self.protocol != "remote":
            raise FieldError(
                "data_bitrate",
                "socketcand carries no CAN FD frame: protocol: remote serves an FD bus",
            )


@dataclass(frozen=True)
class EmulatorAxis(PlantFields):
    """One drive of several on the bus, with its own node id and motor: the top level's where
    a key is not given (a mapping such as ``lugre:`` merged key by key), else the defaults'."""

    RANGES: ClassVar[Ranges] = {**PlantFields.RANGES, "node_id": (0, 127)}

    node_id: int = field(kw_only=True)


@dataclass(frozen=True)
class CiA402Quirks(Checked):
    """How the emulated drive departs from the ideal one (``cia402:`` in its settings)."""

    RANGES: ClassVar[Ranges] = {
        "statusword_lag": (0, 16),
        "mode_switch_ms": (0.0, 60000.0),
        "sync_watch_periods": (1.0, 1e6),
    }

    eds: str | None = None  # the drive's EDS; default the shipped generic CST drive
    start_in_fault: bool = False  # as after a power cycle with an error latched
    statusword_lag: int = 0  # SYNCs by which the statusword in TPDO1 lags the state
    refuse_cst: bool = False  # takes 0x6060 = 10, but 0x6061 stays at its old mode
    mode_switch_ms: float = 0.0  # 0x6061 shows a new mode this long after 0x6060 asked for it
    # run in real time, it faults (EMCY 0x8100) after this many SYNC periods (0x1006) with
    # no SYNC, in operation enabled (CANopenNode's 1.5; null: no watch)
    sync_watch_periods: float | None = 1.5


@dataclass(frozen=True)
class ODriveQuirks(Checked):
    """How the emulated ODrive departs from one set up for this loop (``odrive:`` in its settings)."""

    RANGES: ClassVar[Ranges] = {
        "encoder_msg_rate_ms": (0.001, 10000.0),
        "heartbeat_msg_rate_ms": (1.0, 10000.0),
        "torques_msg_rate_ms": (1.0, 10000.0),
        "vel_limit": (1e-3, 1e4),
        "vel_gain": (1e-6, 1e4),
        "vel_limit_tolerance": (1.0, 100.0),
    }

    # ms between two Get_Encoder_Estimates: the drive's config.can.encoder_msg_rate_ms (0.6)
    # or encoder_rate_ms (0.5.6, 10 by default); null: one a sample, as the loop wants
    encoder_msg_rate_ms: float | None = None
    # the heartbeat goes out on its timer only, state changes included (the factory's 100 ms)
    heartbeat_msg_rate_ms: float = 100.0
    # 0.6's Get_Torques (config.can.torques_msg_rate_ms; the factory's 0 is off: null)
    torques_msg_rate_ms: float | None = 10.0
    # controller.config.vel_limit, turn/s: in torque control the torque is held within
    # (+-vel_limit - vel) * vel_gain, and beyond vel_limit_tolerance of it the axis disarms
    # (OVERSPEED).  The factory sets 2 turn/s and 1/6 N m/(turn/s); null: no limit, as an
    # axis set up for this loop (enable_torque_mode_vel_limit and enable_overspeed_error off)
    vel_limit: float | None = None
    vel_gain: float = 1.0 / 6.0
    vel_limit_tolerance: float = 1.2


@dataclass(frozen=True)
class MeasuredTorque(Checked):
    """How a drive measures the torque it reports (``measured_torque:``): the current
    loop's first-order lag behind the torque applied, white noise and a ripple with
    position, the last two in fractions of ``rated_torque``.  Reported by the drives whose
    protocol carries a measured torque (CiA 402's 0x6077, ODrive's Torque_Estimate, MIT
    mode's and moteus's replies); the built-in drive reports the torque it applied."""

    RANGES: ClassVar[Ranges] = {
        "lag_ms": (0.0, 1000.0),
        "noise": (0.0, 1.0),
        "ripple": (0.0, 1.0),
        "ripple_per_rev": (0, 10000),
    }

    lag_ms: float = 0.16  # the time constant of a current loop of 1 kHz bandwidth
    noise: float = 0.01  # 1 sigma; 3 sigma is the 3 % by which AMK says 0x6077 may differ
    ripple: float = 0.0  # amplitude
    ripple_per_rev: int = 6  # periods per mechanical revolution
    seed: int = 0


@dataclass(frozen=True)
class MitMotor(MitSettings):
    """The emulated MIT-mode motor (``mit:`` in its settings): its ranges, ids and firmware
    as the controller's, and what its firmware does."""

    RANGES: ClassVar[Ranges] = {
        **MitSettings.RANGES,
        "fault_code": (1, 255),
        "temperature": (-40, 215),
        "voltage": (0.0, 40.0),
        "zero_silence_ms": (0.0, 60000.0),
    }

    # in fault: CubeMars's error code (null: 2, over-current), Damiao's state (null: 0xA, over-current)
    fault_code: int | None = None
    temperature: float = 30.0  # deg C, where the reply has it
    voltage: float = 24.0  # V, in Katz firmware's 7-byte reply
    zero_silence_ms: float = 1000.0  # after set zero outside motor mode: writing flash, no reply


@dataclass(frozen=True)
class MoteusDrive(Checked):
    """The emulated moteus (``moteus:`` in its settings)."""

    RANGES: ClassVar[Ranges] = {
        "fault_code": (32, 127),
        "prefix": (0, 0x1FFF),
        "position_min": (-1e9, 1e9),
        "position_max": (-1e9, 1e9),
        "max_velocity": (0.0, 1e6),
    }

    fault_code: int = 33  # the fault register in mode 1 (33: motor driver fault)
    prefix: int = 0  # the 13-bit can_prefix of its ids
    # its limits in position mode (null: none): beyond them the torque that would go further
    # is cut, and the fault register says which (96: servo.max_velocity, 103: servopos)
    position_min: float | None = None  # revolutions (servopos.position_min)
    position_max: float | None = None  # revolutions (servopos.position_max)
    max_velocity: float | None = None  # Hz (servo.max_velocity)


@dataclass(frozen=True)
class EmulatorSettings(SharedDriveSettings, PlantFields):
    """Everything ``emulator run`` needs; the drive's side shared with the controller's
    settings is :class:`~drive.settings.shared.SharedDriveSettings` (profile, DBC, rate, encoder)."""

    # each of several drives takes the top level's motor where its entry does not say
    # (drive.settings.loader.inherited): its plant, inertia, friction
    AXES_INHERIT: ClassVar[tuple[tuple[str, ...], tuple[str, ...]]] = (
        tuple(f.name for f in fields(PlantFields)),
        (),
    )
    RANGES: ClassVar[Ranges] = {
        **SharedDriveSettings.RANGES,
        **PlantFields.RANGES,
        "transport_delay_samples": (0, 1000),
        "torque_limit": (1e-06, 10000.0),
        "watchdog_ms": (0.01, 60000.0),
        "status_every": (1, 100000),
    }

    bus: dict[str, Any] = field(default_factory=lambda: {"interface": "virtual", "channel": "friction-drive"})
    serve: ServeSettings | None = None
    rated_torque: float = 1.0  # N m: 0x6076 of the CiA 402 drive, the scale of measured_torque
    measured_torque: MeasuredTorque = field(default_factory=MeasuredTorque)
    cia402: CiA402Quirks = field(default_factory=CiA402Quirks)  # its EDS and quirks
    odrive: ODriveQuirks = field(default_factory=ODriveQuirks)
    mit: MitMotor = field(default_factory=MitMotor)
    moteus: MoteusDrive = field(default_factory=MoteusDrive)
    mode: Literal["realtime", "lockstep"] = "realtime"
    transport_delay_samples: int = 0
    torque_limit: float = 100.0
    watchdog_ms: float = 100.0  # counted in drive samples: no fresh command for this long faults
    status_every: int = 10
    truth: bool = False
    duration_s: float | None = None
    faults: FaultSettings = field(default_factory=FaultSettings)
    axes: list[EmulatorAxis] | None = None  # several drives (node ids); else the one above
    # as the controller asks the kernel for real time (a drive's firmware is not starved by
    # the other programs of the machine; the emulator playing it should not be either)
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    def rules(self) -> None:
        """Node ids the profile can address (distinct drives), and one bus: served, or configured."""
        if self.axes is None:
            check_node_id(self.profile, self.node_id, firmware=self.firmware)
        else:
            check_node_ids(
                self.profile, [a.node_id for a in self.axes], what="drives", firmware=self.firmware
            )
        check_mit(
            self.profile, self.mit, [self.node_id] if self.axes is None else [a.node_id for a in self.axes]
        )
        interface = self.bus.get("interface")
        if self.profile == "moteus" and self.serve is not None and self.serve.data_bitrate is None:
            raise FieldError(
                "serve",
                "a moteus speaks CAN FD: serve it with protocol: remote and data_bitrate: 5000000",
            )
        if self.serve is not None and interface not in (None, "virtual"):
            raise FieldError(
                "serve",
                f"it hosts the emulator's own bus, so the drive cannot also be on bus interface "
                f"{interface}: drop serve, or the bus",
            )

    @property
    def watchdog_samples(self) -> int:
        return max(1, round(self.watchdog_ms * 1e-3 * self.rate_hz))

    def per_axis(self) -> list[EmulatorSettings]:
        """One settings object per drive node."""
        if not self.axes:
            return [self]
        return [
            replace(
                self,
                axes=None,
                node_id=a.node_id,
                **{f.name: getattr(a, f.name) for f in fields(PlantFields)},
            )
            for a in self.axes
        ]


def load_emulator_settings(
    path: str | Path | None,
    overrides: dict[str, Any] | None = None,
    bus: dict[str, Any] | None = None,
    data: dict[str, Any] | None = None,
) -> EmulatorSettings:
    """The file's settings (defaults where absent), ``overrides`` laid over them; ``bus``:
    keys of the bus from the command line, over the file's; ``data``: the file's mapping,
    where the caller read it already."""
    overrides = dict(overrides or {})
    if data is None:
        data = load_yaml(path) if path is not None else {}  # read once: its bus is looked at below
    if bus:
        base = data.get("bus")
        # a bus given on the command line alone is a virtual one, not the default's channel
        overrides["bus"] = {**(base if isinstance(base, dict) else {"interface": "virtual"}), **bus}
    return load(EmulatorSettings, path, overrides, data=data)
