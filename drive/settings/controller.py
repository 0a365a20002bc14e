"""The ``drive run`` settings (file, Python, command line), and how they map onto the core's
configuration and the drive's profile."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar, Literal, NamedTuple

from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum
from drive.core.envelope import EnvelopeConfig
from drive.core.hydraulic_observer import HydraulicCoefficients
from drive.core.laws import TrackingGains
from drive.core.observer import ObserverParams, ObserverState
from drive.core.reference import Reference, make_reference, span
from drive.core.terms import AxisTerms
from drive.errors import ConfigError
from drive.files import read_capped
from drive.protocol.profile import DriveProfile
from drive.protocol.profiles.builtin import BuiltinProfile
from drive.protocol.profiles.cia402 import CiA402Profile
from drive.protocol.profiles.mit import MitProfile
from drive.protocol.profiles.odrive import ODriveProfile, odrive_dbc
from drive.settings.address import parse_address
from drive.settings.loader import COMMAND_LINE, load
from drive.settings.realtime import RealtimeSettings
from drive.settings.schema import Checked, FieldError, Ranges
from drive.settings.shared import (
    MitSettings,
    MoteusSettings,
    SharedDriveSettings,
    check_mit,
    check_node_id,
    check_node_ids,
)

LOCKSTEP_WAIT_S = 5.0  # s a lockstep peer may take to answer: a loaded host's stall, not the drive's


@dataclass(frozen=True)
class EnvelopeSettings(Checked):
    """What the axis is kept within (:mod:`drive.core.envelope`); each limit off by default."""

    RANGES: ClassVar[Ranges] = {
        "window": (-1e9, 1e9),
        "speed_limit": (1e-06, 1e6),
        "speed_tolerance": (1.0, 100.0),
        "torque_slew": (1e-06, 1e9),
        "runaway_samples": (0, 32),
    }

    window: list[float] | None = None  # [low, high], rad: outside it the run stops; braked before
    speed_limit: float | None = None  # rad/s of estimated speed, beyond which no torque speeds it up
    speed_tolerance: float = 1.2  # beyond this many speed limits: a stop (ODrive's vel_limit_tolerance)
    torque_slew: float | None = None  # N m/s, the command's largest change
    runaway_samples: int = 6  # saturated samples before a runaway may be judged; 0: no check

    def rules(self) -> None:
        """A window is two positions, the lower first."""
        w = self.window
        if w is not None and (len(w) != 2 or not w[0] < w[1]):
            raise FieldError("window", f"expected [low, high] with low < high, got {w}")

    def config(self, count: float) -> EnvelopeConfig:
        """The core's :class:`~drive.core.envelope.EnvelopeConfig` of these settings, on an
        encoder of ``count`` rad."""
        return EnvelopeConfig(
            window=None if self.window is None else (self.window[0], self.window[1]),
            speed_limit=math.inf if self.speed_limit is None else self.speed_limit,
            speed_tolerance=self.speed_tolerance,
            torque_slew=math.inf if self.torque_slew is None else self.torque_slew,
            runaway_samples=self.runaway_samples,
            count=count,
        )


@dataclass(frozen=True)
class TermsSettings(Checked):
    """The position torques the observer estimates and the law cancels
    (:mod:`drive.core.terms`); each off by default."""

    RANGES: ClassVar[Ranges] = {
        "cogging_periods": (0, 100000),
        "cogging_harmonics": (1, 16),
        "gain": (1e-06, 1e9),
    }

    load: bool = False  # a constant torque
    gravity: bool = False  # m g l sin(x - x0), x at the load, rad
    cogging_periods: int = 0  # N, cogging periods a revolution; 0: none
    cogging_harmonics: int = 1  # k = 1..K of N
    gain: float = 1000.0  # the estimates' adaptation gain
    torque_gain: bool = False  # the torque constant's error: the axis applies (1 + d) x the command
    # the estimates' start, by name (load, gravity_sin, cogging1_cos, ...), per unit inertia
    # as initial_theta1 and 2 are (drive commission writes what it measured); absent: 0
    initial: dict[str, float] = field(default_factory=dict)

    def rules(self) -> None:
        """Each initial estimate is of a term asked for, and a number."""
        names = self._terms().names()
        for name, value in self.initial.items():
            if name not in names:
                asked = f"expected one of the terms asked for {names}, got {name!r}"
                raise FieldError(f"initial.{name}", asked)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise FieldError(f"initial.{name}", f"expected a finite number, got {value!r}")

    def _terms(self, initial: tuple[float, ...] = ()) -> AxisTerms:
        return AxisTerms(
            self.load,
            self.gravity,
            self.cogging_periods,
            self.cogging_harmonics,
            self.gain,
            self.torque_gain,
            initial,
        )

    def config(self) -> AxisTerms | None:
        if not (self.load or self.gravity or self.cogging_periods or self.torque_gain):
            return None
        names = self._terms().names()
        start = tuple(float(self.initial.get(n, 0.0)) for n in names) if self.initial else ()
        return self._terms(start)


@dataclass(frozen=True)
class ControllerSettings(Checked):
    """Observer and tracking law (see :class:`drive.core.controller.ControllerConfig`)."""

    RANGES: ClassVar[Ranges] = {
        "k1": (1e-06, 1000000.0),
        "vartheta": (0.001, 1000000.0),
        "alpha1": (0.0, 100000000.0),
        "alpha2": (0.0, 100000000.0),
        "poles": (-1000000.0, -1e-06),
        "bandwidth": (1e-03, 1e5),
        "inertia": (1e-09, 1000000.0),
        "torque_limit": (1e-06, 10000.0),
        "initial_speed": (-10000.0, 10000.0),
        "initial_theta1": (-1000000.0, 1000000.0),
        "initial_theta2": (-1000000.0, 1000000.0),
        "excitation_window": (0.001, 3600.0),
        "theta2_bound": (0.0, 1000000.0),
    }

    k1: float = 1.0
    vartheta: float = 100.0
    alpha1: float = 100.0
    alpha2: float = 100.0
    poles: list[float] | None = None
    # rad/s: three poles at -bandwidth, the error's integral among the states (alpha0);
    # stated instead of alpha1, alpha2 or poles
    bandwidth: float | None = None
    # None: not stated; only the emulator runs without them (EMULATED_AXIS below)
    inertia: float | None = None
    torque_limit: float | None = None
    initial: Literal["paper", "estimates"] = "estimates"
    initial_speed: float = 0.0
    initial_theta1: float = 0.0
    initial_theta2: float = 0.0
    excitation_window: float = 2.0
    hydraulic: HydraulicCoefficients | None = None
    theta2_bound: float = 1.5
    law: Literal["sampled", "paper"] = "sampled"  # eq. (22) at mid-sample, or as the paper reads
    # the observer's position held within the inner half of each count's cell, of
    # encoder_bits (docs/sampled-law.md); false: each count's centre taken as exact
    count_cell: bool = True
    envelope: EnvelopeSettings = field(default_factory=EnvelopeSettings)
    terms: TermsSettings = field(default_factory=TermsSettings)

    def rules(self) -> None:
        """Poles come in a pair; a bandwidth replaces them; the hydro-mechanical observer
        takes no position terms."""
        if self.poles is not None and len(self.poles) != 2:
            raise FieldError("poles", f"expected two real poles, got {self.poles}")
        if self.bandwidth is not None and self.poles is not None:
            raise FieldError("bandwidth", "expected either bandwidth or poles, got both")
        if self.hydraulic is not None and self.terms.config() is not None:
            raise FieldError("terms", "expected none with hydraulic: its observer takes no position terms")

    def gains(self) -> TrackingGains:
        """The law's gains as stated: a bandwidth, poles, or alpha1 and alpha2."""
        if self.bandwidth is not None:
            return TrackingGains.from_bandwidth(self.bandwidth)
        if self.poles:
            return TrackingGains.from_poles(*self.poles)
        return TrackingGains(self.alpha1, self.alpha2)


EMULATED_AXIS = (1.0, 100.0)  # the paper's J, kg m^2, and a torque limit, N m: the emulator's motor


@dataclass(frozen=True)
class ReferenceSettings(Checked):
    """What the axis tracks: a reference of :mod:`drive.core.reference` and its parameters."""

    type: Literal["chirp", "step-ramp", "constant", "sine"] = "chirp"
    params: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class AxisSettings(Checked):
    """One axis of several on the bus: its node id, controller and reference."""

    RANGES: ClassVar[Ranges] = {"node_id": SharedDriveSettings.RANGES["node_id"]}

    node_id: int
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)


@dataclass(frozen=True)
class LogSettings(Checked):
    """The traffic log: its file (the suffix picks the format; ``.mcap`` adds the decoded
    channels), rotated at ``max_bytes`` (0: never); ``foxglove``: ``HOST:PORT`` to serve the
    same channels live to Foxglove (null: none)."""

    RANGES: ClassVar[Ranges] = {
        "max_bytes": (0, 1099511627776),
    }

    file: str | None = None
    max_bytes: int = 0
    foxglove: str | None = None
    # the live view's process yields the CPU to all else (SCHED_IDLE): on a busy machine it
    # then falls behind and loses rows, counted, rather than take the run's CPU
    foxglove_idle: bool = True

    def rules(self) -> None:
        """The live view's address reads as HOST:PORT."""
        if self.foxglove is not None:
            try:
                parse_address(self.foxglove)
            except ConfigError as exc:
                raise FieldError("foxglove", str(exc).split(": ", 1)[1]) from None


@dataclass(frozen=True)
class E2ESettings(Checked):
    """The E2E state machine of every received protected message."""

    RANGES: ClassVar[Ranges] = {"window": (1, 64), "max_errors": (0, 63)}

    window: int = 16  # last checks remembered
    max_errors: int = 4  # more errors than this in the window: the stream is invalid, safe stop

    def rules(self) -> None:
        """Fewer errors allowed than the window remembers."""
        if self.max_errors >= self.window:
            raise FieldError(
                "max_errors", f"expected fewer than window ({self.window}), got {self.max_errors}"
            )


@dataclass(frozen=True)
class CiA402Settings(Checked):
    """How a CiA 402 drive is configured by SDO before the run (profile cia402)."""

    RANGES: ClassVar[Ranges] = {
        "heartbeat_ms": (1, 65535),
        "fault_reset_s": (0.001, 60.0),
        "fault_reset_tries": (1, 100),
        "sdo_timeout_s": (0.001, 60.0),
        "torque_actual_band": (0.0, 10.0),
        "torque_actual_among": (1, 1000),
        "master_node_id": (1, 127),
        "master_heartbeat_ms": (0, 65535),
        "heartbeat_consumer_ms": (0, 65535),
        "mode_switch_s": (0.0, 60.0),
    }

    eds: str | None = None  # the drive's EDS file; default: the shipped generic CST drive
    pdo_mapping: Literal["write", "check"] = "write"  # write RPDO1/TPDO1 by SDO, or only check them
    heartbeat_ms: int = 100  # producer heartbeat time 0x1017 to set; silent for 1.5 of it: a lost drive
    fault_reset_s: float = 0.4  # drive time given to each fault reset (python-canopen waits 0.4 s)
    fault_reset_tries: int = 3
    sdo_timeout_s: float = 0.5  # per SDO answer
    # how far 0x6077, which drives compute from the measured currents, may stray from the
    # torque applied, in rated torques 0x6076 (AMK: up to 3 %); 0: the drive echoes it
    torque_actual_band: float = 0.1
    # of how many of the last commands a TPDO1's 0x6077 may be: the one taken at the SYNC
    # before, or the one before it; more where a gateway delays the drive's frames (then a
    # second sender's torque within the commands' span over as many ticks goes unseen)
    torque_actual_among: int = 3
    # the controller's own heartbeat (0x700 + master_node_id), every master_heartbeat_ms
    # while it runs; the drive's consumer 0x1016 is set to heartbeat_consumer_ms of it, so a
    # drive whose controller died faults (its 0x6007 reaction) instead of holding the torque
    # (0: neither)
    master_node_id: int = 127
    master_heartbeat_ms: int = 50
    heartbeat_consumer_ms: int = 150
    # how long 0x6061 may take to show mode 10 after 0x6060 = 10, polled every 20 ms
    # (ros2_canopen waits 5 s, python-canopen 0.5 s)
    mode_switch_s: float = 5.0


@dataclass(frozen=True)
class ODriveSettings(Checked):
    """What the controller must know of the ODrive's own configuration (profile odrive)."""

    RANGES: ClassVar[Ranges] = {"vel_limit": (1e-3, 1e4), "vel_limit_tolerance": (1.0, 100.0)}

    # the drive's controller.config.vel_limit, turn/s (the factory's 2): in torque control it
    # holds the torque within (+-vel_limit - vel) * vel_gain, so beyond it the torque turns
    # against the command, and beyond vel_limit_tolerance of it the axis disarms.  The
    # envelope keeps the axis under ODRIVE_SPEED_SHARE of it.  null: the drive's are off
    # (enable_torque_mode_vel_limit and enable_overspeed_error false)
    vel_limit: float | None = 2.0
    vel_limit_tolerance: float = 1.2


ODRIVE_SPEED_SHARE = 0.9  # of the ODrive's vel_limit, where the envelope stops speeding the axis up


class AxisPlan(NamedTuple):
    """One axis as the settings describe it, its objects built."""

    node_id: int
    name: str
    config: ControllerConfig
    reference: Reference


@dataclass(frozen=True)
class DriveSettings(SharedDriveSettings):
    """Everything ``drive run`` needs; every key has a default.  The drive's side of it
    (profile, DBC, rate, encoder) is :class:`~drive.settings.shared.SharedDriveSettings`,
    which the emulator's settings share."""

    # each of several axes takes the top level's controller under its own, and its reference
    # where it states none (drive.settings.loader.inherited)
    AXES_INHERIT: ClassVar[tuple[tuple[str, ...], tuple[str, ...]]] = (("controller",), ("reference",))
    RANGES: ClassVar[Ranges] = {
        **SharedDriveSettings.RANGES,
        "telemetry_every": (0, 1000000),
        # a safety ceiling (5 s at 1 kHz), well within the 32767 samples the built-in
        # feedback's 16-bit index can tell
        "feedback_timeout_ticks": (1, 5000),
        "feedback_wait_s": (0.001, 60.0),
        "enable_timeout_s": (0.01, 60.0),
        "listen_s": (0.0, 5.0),
        "max_speed": (0.001, 100000.0),
    }

    bus: dict[str, Any] = field(default_factory=dict)
    rated_torque: float | None = None  # N m, the CiA 402 drive's 0x6076 (None: read from the drive)
    cia402: CiA402Settings = field(default_factory=CiA402Settings)
    mit: MitSettings = field(default_factory=MitSettings)
    moteus: MoteusSettings = field(default_factory=MoteusSettings)
    odrive: ODriveSettings = field(default_factory=ODriveSettings)
    # default drive; local for profile mit, whose motor sends nothing unasked
    clock: Literal["drive", "local"] = None  # type: ignore[assignment]  # resolved in __post_init__
    duration_s: float | None = None
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    axes: list[AxisSettings] | None = None  # several axes (node ids); else the one above
    # the built-in telemetry every this many answered samples, 0: off; default 10 for the
    # built-in drive, off for the others (their bus is the drive's: its ids are the drive's)
    telemetry_every: int = None  # type: ignore[assignment]  # resolved in __post_init__
    feedback_timeout_ticks: int = 50
    # wall-clock wait for a position; default feedback_timeout_ticks / rate_hz. A lockstep
    # peer runs at its own pace, not the drive's rate, and needs longer.
    feedback_wait_s: float | None = None
    e2e: E2ESettings = field(default_factory=E2ESettings)
    enable_timeout_s: float = 2.0
    # before it sends anything, the bus is heard this long: a frame on an id this controller
    # sends is another master's, and the run does not start (0: not heard)
    listen_s: float = 0.05
    clear_faults: bool = False  # clear a fault the drive latched before this run, then enable
    max_speed: float = 200.0  # rad/s; a feedback step implying more is an encoder jump
    log: LogSettings = field(default_factory=LogSettings)
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    def __post_init__(self) -> None:
        if self.telemetry_every is None:
            object.__setattr__(self, "telemetry_every", 10 if self.profile == "builtin" else 0)
        if self.clock is None:
            object.__setattr__(self, "clock", "local" if self.profile in ("mit", "moteus") else "drive")
        super().__post_init__()

    def rules(self) -> None:
        """The node id, or each axis's (distinct), within what the profile can address."""
        if self.axes is None:
            check_node_id(self.profile, self.node_id, firmware=self.firmware)
        else:
            check_node_ids(self.profile, [a.node_id for a in self.axes], firmware=self.firmware)
        check_mit(self.profile, self.mit, [a.node_id for a in self.axis_list()])
        c = self.cia402
        if self.profile == "cia402" and c.master_node_id in [a.node_id for a in self.axis_list()]:
            raise FieldError(
                "cia402.master_node_id", f"{c.master_node_id} is a drive's node id: expected another"
            )
        if (
            self.profile == "cia402"
            and c.heartbeat_consumer_ms
            and c.heartbeat_consumer_ms <= c.master_heartbeat_ms
        ):
            raise FieldError(
                "cia402.heartbeat_consumer_ms",
                f"expected more than master_heartbeat_ms ({c.master_heartbeat_ms}), "
                f"got {c.heartbeat_consumer_ms}",
            )
        if self.profile in ("mit", "moteus") and self.clock == "drive" and self.feedback_wait_s is None:
            raise FieldError(
                "clock",
                f"a {self.profile} drive replies at once to each frame, so it cannot pace the loop: "
                "expected local",
            )

    def make_profile(self, node_id: int) -> DriveProfile:
        """The profile of the drive at ``node_id``, as these settings describe it."""
        if self.profile == "odrive":  # a lockstep peer's samples pass at its pace, not the wall's
            return ODriveProfile(node_id, odrive_dbc(self.firmware), self.dt, self.drive_time_is_wall_time)
        if self.profile == "cia402":
            c = self.cia402
            return CiA402Profile(
                node_id,
                self.rated_torque,
                self.encoder_bits,
                self.rate_hz,
                c.fault_reset_s,
                c.fault_reset_tries,
                torque_actual_band=c.torque_actual_band,
                torque_actual_among=c.torque_actual_among,
                master_id=c.master_node_id,
                master_heartbeat_ms=c.master_heartbeat_ms if c.heartbeat_consumer_ms else 0,
            )
        if self.profile == "mit":
            m = self.mit
            return MitProfile(m.codec(node_id), m.set_zero, m.zero_wait_s, m.torque_band)
        if self.profile == "moteus":
            from drive.protocol.profiles.moteus import MoteusProfile  # the moteus package: an extra

            return MoteusProfile(node_id, self.moteus.source_id, self.moteus.prefix, self.moteus.limits)
        return BuiltinProfile(self.codec, self.encoder_bits, self.command_hold_samples)

    def axis_name(self, node_id: int) -> str:
        """How the summary, the log's reader and the messages name the axis at ``node_id``."""
        return "axis0" if self.axes is None else f"node{node_id}"

    def axis_list(self) -> list[AxisSettings]:
        """The axes to run: ``axes``, or the single one of the top-level keys."""
        return self.axes or [AxisSettings(self.node_id, self.controller, self.reference)]

    @cached_property
    def axis_plans(self) -> tuple[AxisPlan, ...]:
        """Each axis's controller configuration and reference, built (and so checked) once:
        by :func:`load_settings`, else at first use; the loop's axes take these."""
        plans = []
        for i, axis in enumerate(self.axis_list()):
            reference = self.make_reference(axis.reference)
            where = "controller" if self.axes is None else f"axes[{i}].controller"
            self.check_window(axis.controller.envelope, reference, f"{where}.envelope.window")
            plans.append(
                AxisPlan(
                    axis.node_id,
                    self.axis_name(axis.node_id),
                    self.controller_config(controller=axis.controller),
                    reference,
                )
            )
        return tuple(plans)

    def unstated(self) -> list[str]:
        """The keys of the inertia and the torque limit that no axis's settings state."""
        keys = []
        for i, axis in enumerate(self.axis_list()):
            where = "controller" if self.axes is None else f"axes[{i}].controller"
            c = axis.controller
            keys += [f"{where}.{key}" for key in ("inertia", "torque_limit") if getattr(c, key) is None]
        return keys

    @property
    def drive_time_is_wall_time(self) -> bool:
        """Whether the drive's samples pass at the wall clock's pace: not against a lockstep
        peer (``feedback_wait_s`` set), whose samples pass by the commands alone."""
        return self.feedback_wait_s is None

    def in_lockstep(self) -> DriveSettings:
        """These settings against a peer that advances a sample per command (the
        emulator's in-process bus): its samples pass at the programs' pace, not the wall
        clock's, so positions are never timed against the wall clock and a position is
        waited for ``LOCKSTEP_WAIT_S`` (unless the settings say how long)."""
        if self.feedback_wait_s is not None:
            return self
        return dataclasses.replace(self, feedback_wait_s=LOCKSTEP_WAIT_S)

    def require_stated(self, emulated: bool) -> None:
        """A drive that is not the emulator's is not run on the paper's inertia and torque
        limit: each must be stated (``drive commission`` measures and writes them)."""
        keys = self.unstated()
        if keys and not emulated:
            j, limit = EMULATED_AXIS
            raise ConfigError(
                f"{', '.join(keys)} not set: a real axis is not the emulator's (J = {j:g} kg m^2, "
                f"{limit:g} N m); measure it with 'drive commission', or state both"
            )

    def check_window(self, envelope: EnvelopeSettings, reference: Reference, key: str) -> None:
        """A reference that leaves the window over the run is refused before any drive is
        enabled, named by ``key``."""
        if envelope.window is None:
            return
        low, high = envelope.window
        lo, hi = span(reference, self.duration_s)
        if lo < low or hi > high:
            over = "for ever" if self.duration_s is None else f"in {self.duration_s:g} s"
            raise ConfigError(
                f"{key}: the reference reaches [{lo:.6g}, {hi:.6g}] rad {over}, outside the window "
                f"[{low:g}, {high:g}]: scale the reference into it, or widen the window"
            )

    def controller_config(
        self, torque_resolution: float | None = None, controller: ControllerSettings | None = None
    ) -> ControllerConfig:
        """The :class:`ControllerConfig` of ``controller`` (default: the file's top-level one)."""
        c = controller or self.controller
        return ControllerConfig(
            dt=self.dt,
            observer=ObserverParams(k1=c.k1, vartheta=c.vartheta),
            gains=c.gains(),
            inertia=EMULATED_AXIS[0] if c.inertia is None else c.inertia,
            torque_limit=EMULATED_AXIS[1] if c.torque_limit is None else c.torque_limit,
            initial=c.initial,
            initial_estimates=ObserverState(c.initial_speed, c.initial_theta1, c.initial_theta2),
            excitation_window=c.excitation_window,
            hydraulic=c.hydraulic,
            theta2_bound=c.theta2_bound,
            torque_resolution=torque_resolution,
            law=c.law,
            position_quantum=self.position_step if c.count_cell else None,
            envelope=self.drive_envelope(c.envelope.config(self.position_step)),
            terms=c.terms.config(),
        )

    def drive_envelope(self, envelope: EnvelopeConfig) -> EnvelopeConfig:
        """``envelope`` within the drive's own speed limit, where it has one (ODrive's
        vel_limit in torque control): a speed limit above it is refused, none is set to
        :data:`ODRIVE_SPEED_SHARE` of it."""
        o = self.odrive
        if self.profile != "odrive" or o.vel_limit is None:
            return envelope
        drive = 2.0 * math.pi * o.vel_limit  # rad/s
        keep = ODRIVE_SPEED_SHARE * drive
        said = (
            f"the ODrive's vel_limit {o.vel_limit:g} turn/s ({drive:.3g} rad/s; odrive.vel_limit, "
            "its axis's controller.config.vel_limit)"
        )
        if envelope.speed_limit == math.inf:
            return dataclasses.replace(envelope, speed_limit=keep)
        if envelope.speed_limit > drive or (
            envelope.speed_limit * envelope.speed_tolerance >= drive * o.vel_limit_tolerance
        ):
            raise ConfigError(
                f"controller.envelope.speed_limit: {envelope.speed_limit:g} rad/s, and the stop at "
                f"{envelope.speed_tolerance:g} x it, must stay under {said}, beyond which the drive "
                f"turns its torque against the command, and {o.vel_limit_tolerance:g} x it, where it "
                "disarms: lower the speed limit, or raise the drive's vel_limit and odrive.vel_limit"
            )
        return envelope

    @property
    def position_step(self) -> float:
        """The step of the positions the drive reports, rad: its encoder's count, or (MIT
        mode) the reply's 16-bit code over the motor's position range."""
        if self.profile == "mit":
            return 2 * self.mit.ranges().p_max / 0xFFFF
        return quantum(self.encoder_bits)

    def make_reference(self, reference: ReferenceSettings | None = None) -> Reference:
        """The reference of ``reference`` (default: the file's top-level one)."""
        r = reference or self.reference
        return make_reference(r.type, **r.params)


MAX_EDS_BYTES = 4 << 20  # an EDS lists a drive's objects: a few hundred kB at most


def load_settings(
    path: str | Path | None,
    overrides: dict[str, Any] | None = None,
    where: str | None = None,
    overrides_where: str = COMMAND_LINE,
) -> DriveSettings:
    """Settings from a YAML file (or defaults), with ``overrides`` laid over them
    (:func:`drive.settings.loader.load`); ``where``, ``overrides_where``: how errors name
    the file's values (default: the file, else "defaults") and the overrides'."""
    settings = load(DriveSettings, path, overrides, where, overrides_where)
    where = (overrides_where if overrides else where) or (str(path) if path is not None else "defaults")
    eds = settings.cia402.eds
    if settings.profile == "cia402" and eds is not None:
        try:
            read_capped(eds, "the drive's EDS", MAX_EDS_BYTES)
        except ConfigError as exc:
            raise ConfigError(f"{where}: cia402.eds: {exc}") from None
    try:
        settings.axis_plans  # noqa: B018  # built now, so that a bad value names the file
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return settings
