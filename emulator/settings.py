"""The ``emulator run`` configuration file."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Literal

from drive.base.realtime import RealtimeSettings
from drive.configfile import build, load_yaml
from drive.errors import ConfigError
from drive.protocol.codec import Roles
from drive.protocol.profile import check_node_ids
from emulator.cia402_drive import CiA402Quirks
from emulator.faults import FaultSettings


@dataclass(frozen=True)
class ServeSettings:
    """The socketcand server through which other processes join the emulated drive's bus."""

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "port": (0, 65535),
        "max_clients": (1, 1024),
        "queue_bytes": (1024, 16 * 2**20),
        "handshake_s": (0.01, 60.0),
    }

    host: str = "127.0.0.1"
    port: int = 29536  # socketcand's own; 0: any free port, the chosen one is printed
    channel: str = "emulator"  # the bus name a client opens
    allow_remote: bool = False  # a host other than loopback exposes an unauthenticated torque bus
    max_clients: int = 16  # one more is refused
    queue_bytes: int = 65536  # bytes queued for a client that does not read, then it is dropped
    handshake_s: float = 2.0  # to open the bus and enter raw mode, from connecting

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port must be between 0 and 65535, got {self.port}")
        from emulator.server import is_loopback

        if not is_loopback(self.host) and not self.allow_remote:
            raise ConfigError(
                f"host {self.host} is not a loopback address (it exposes the torque bus); "
                "allow_remote: true to serve it"
            )
        if not self.channel or any(c.isspace() or c in "<>" for c in self.channel):
            raise ConfigError(f"channel must be a name without spaces or '<>', got {self.channel!r}")


@dataclass(frozen=True)
class EmulatorAxis:
    """One drive of several on the bus, with its own node id and plant."""

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "node_id": (0, 127),
        "initial_position": (-1000000.0, 1000000.0),
        "initial_velocity": (-10000.0, 10000.0),
    }

    node_id: int
    plant: Literal["coulomb", "lugre", "hydraulic"] = "lugre"
    initial_position: float = 0.1
    initial_velocity: float = 0.5


@dataclass(frozen=True)
class EmulatorSettings:
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "node_id": (0, 127),
        "rated_torque": (1e-06, 1000000.0),
        "initial_position": (-1000000.0, 1000000.0),
        "initial_velocity": (-10000.0, 10000.0),
        "encoder_bits": (1, 31),
        "rate_hz": (1.0, 100000.0),
        "transport_delay_samples": (0, 1000),
        "torque_limit": (1e-06, 10000.0),
        "watchdog_ms": (0.01, 60000.0),
        "command_hold_samples": (1, 14),
        "status_every": (1, 100000),
        "duration_s": (0.001, 10000000.0),
    }

    bus: dict[str, Any] = field(default_factory=lambda: {"interface": "virtual", "channel": "friction-drive"})
    serve: ServeSettings | None = None
    dbc: str | None = None
    roles: Roles = field(default_factory=Roles)
    profile: Literal["builtin", "odrive", "cia402"] = "builtin"
    node_id: int = 0
    firmware: Literal["0.5.6", "0.6"] = "0.6"  # the ODrive's firmware line (profile odrive)
    rated_torque: float = 1.0  # N m, 0x6076 of the CiA 402 drive
    cia402: CiA402Quirks = field(default_factory=CiA402Quirks)  # its EDS and quirks
    plant: Literal["coulomb", "lugre", "hydraulic"] = "lugre"
    initial_position: float = 0.1
    initial_velocity: float = 0.5
    encoder_bits: int = 16
    rate_hz: float = 1000.0
    mode: Literal["realtime", "lockstep"] = "realtime"
    transport_delay_samples: int = 0
    torque_limit: float = 100.0
    watchdog_ms: float = 100.0  # counted in drive samples: no fresh command for this long faults
    command_hold_samples: int = 2  # built-in drive: a command applies over at most this many samples
    status_every: int = 10
    truth: bool = False
    duration_s: float | None = None
    faults: FaultSettings = field(default_factory=FaultSettings)
    axes: list[EmulatorAxis] | None = None  # several drives (node ids); else the one above
    # as the controller asks the kernel for real time (a drive's firmware is not starved by
    # the other programs of the machine; the emulator playing it should not be either)
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError(f"rate_hz must be > 0, got {self.rate_hz}")
        if not 1 <= self.encoder_bits <= 31:
            raise ConfigError(f"encoder_bits must be between 1 and 31, got {self.encoder_bits}")
        if self.transport_delay_samples < 0:
            raise ConfigError(f"transport_delay_samples must be >= 0, got {self.transport_delay_samples}")
        if not self.watchdog_ms > 0:
            raise ConfigError(f"watchdog_ms must be > 0, got {self.watchdog_ms}")
        if not 1 <= self.command_hold_samples <= 14:
            raise ConfigError(
                f"command_hold_samples must be between 1 and 14, got {self.command_hold_samples}"
            )
        if self.status_every < 1:
            raise ConfigError(f"status_every must be >= 1, got {self.status_every}")
        if not self.torque_limit > 0:
            raise ConfigError(f"torque_limit must be > 0, got {self.torque_limit}")
        if self.axes is not None:
            check_node_ids(self.profile, [a.node_id for a in self.axes], what="drives")
        interface = self.bus.get("interface")
        if self.serve is not None and interface not in (None, "virtual"):
            raise ConfigError(
                f"serve hosts the emulator's own bus, so the drive cannot also be on bus interface "
                f"{interface}: drop serve, or the bus"
            )

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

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
                plant=a.plant,
                initial_position=a.initial_position,
                initial_velocity=a.initial_velocity,
            )
            for a in self.axes
        ]


def load_emulator_settings(
    path: str | Path | None, overrides: dict[str, Any] | None = None, bus: dict[str, Any] | None = None
) -> EmulatorSettings:
    """The file's settings (defaults where absent), ``overrides`` on top; ``bus``: keys of
    the bus from the command line, over the file's."""
    data: dict[str, Any] = load_yaml(path) if path is not None else {}
    data.update(overrides or {})
    if bus:
        base = data.get("bus")
        data["bus"] = {**(base if isinstance(base, dict) else {"interface": "virtual"}), **bus}
    return build(EmulatorSettings, data, str(path) if path is not None else "defaults")
