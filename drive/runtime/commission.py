"""``drive commission``: an unknown axis measured on its drive, and the settings to run it.

The loop, its supervisor, the drive's profile and the safe stop are the ones ``drive run``
uses; only the controller's place is taken by :class:`Commissioner`, which holds the
torques of :class:`~drive.core.commissioning.Commissioning`.  The traffic log is kept,
the positions and torques are identified (:func:`drive.core.identify.identify`), and the
settings written say the inertia, the friction as initial estimates, the torque limit,
the envelope and a reference scaled to the window.  Whatever stops it (Ctrl-C, a fault,
the axis leaving its room) leaves the drive at zero torque, as any run does.
"""

from __future__ import annotations

import math
import sys
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from drive.base.bus import is_lockstep, open_bus, shut, socketcan_config
from drive.core.commissioning import Commissioning, Plan
from drive.core.controller import AdaptiveController
from drive.core.encoder import quantum
from drive.core.envelope import EnvelopeConfig
from drive.core.identify import Identified, NotIdentifiable
from drive.core.identify_terms import FoundTerms, find_terms
from drive.core.laws import axis_bandwidth, observer_gain
from drive.core.reference import Constant
from drive.errors import ConfigError
from drive.runtime.app import run_loop
from drive.runtime.axis import Axis
from drive.runtime.loop import ControlLoop
from drive.runtime.run import Run, make_loop, own_ids
from drive.runtime.traffic_log import TrafficLog
from drive.settings.controller import DriveSettings, load_settings

LONGEST_S = 120.0  # a commissioning that has not finished by then is stopped
SPEED_MARGIN = 2.0  # the envelope's speed limit over the written reference's peak speed
TORQUE_SHARE = 0.5  # of the torque limit, what the written reference may ask at its peak
LOAD_SHARE = 0.01  # of the torque limit: a load found beyond it gets the observer's load term
TERM_SHARE = 0.002  # of the torque limit: gravity or cogging found below it is not kept
REFERENCE_SHARE = 0.05  # of the tracking bandwidth, the written reference's frequency at most (rad/s)
RUN_FIFO_PRIORITY = 40  # SCHED_FIFO of the written settings, below the kernel's IRQ threads (50)


class Commissioner(AdaptiveController):
    """The controller's place in the loop, taken by the commissioning's script: the torque
    it holds is the script's; the positions and what the drive held go into its record."""

    def __init__(self, settings: DriveSettings, script: Commissioning, stop: threading.Event, quantize: Any):
        config = settings.controller_config()
        super().__init__(config, Constant(0.0), quantize)
        self.script = script
        self.stop = stop
        self._next = 0.0

    def observe(self, position: float, samples: int = 1, torque_sum: float | None = None) -> None:
        if self.tick:
            self.sample += samples
        held = None if torque_sum is None or not self.tick else torque_sum / samples
        self.position = position
        self.tick += 1
        self._next = self.script.step(self.sample, position, held)
        if self.script.done:
            self.stop.set()

    def command(self) -> float:
        torque = self.as_sent(self._next)
        self.torque = torque
        return torque


@dataclass
class Commissioned:
    """What ``drive commission`` found; ``settings``: the file written (None: none was)."""

    direction: str = "not measured"
    inertia: float = math.nan
    viscous: float = math.nan
    coulomb: float = math.nan
    load: float = math.nan
    gravity_torque: float = 0.0  # m g l, N m (0: none found)
    gravity_offset: float = 0.0  # x0 of m g l sin(x - x0), rad
    cogging_periods: int = 0  # N (0: none found)
    cogging_torque: float = 0.0  # its first harmonic's amplitude, N m
    breakaway_torque: float = math.nan  # N m from rest, the mean of both ways (the static friction)
    inertia_error: float = math.nan
    residual: float = math.nan
    condition: float = math.nan
    windows: int = 0
    peak_speed: float = math.nan
    seconds: float = 0.0
    settings: str | None = None
    log_file: str | None = None
    error: str | None = None
    fix: str | None = None  # the setting that fixes a reversed direction
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The fields as JSON takes them, in order."""
        return asdict(self)


def commission(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    torque_limit: float,
    window: tuple[float, float],
    out: Path,
    log_path: Path,
    stop: threading.Event,
    progress: bool = False,
    bus: can.BusABC | None = None,
) -> Commissioned:
    """Measure the axis of the settings (its ``node_id``) within ``window`` at up to
    ``torque_limit``; write the settings to run it to ``out``, the traffic to ``log_path``.
    ``bus``: one already open (the caller shuts it down); else the settings' is opened."""
    settings = _settings(settings_path, overrides, torque_limit, window)
    lockstep = is_lockstep(bus if bus is not None else {**settings.bus, **bus_overrides}.get("interface"))
    if lockstep:
        settings = settings.in_lockstep()
    result = Commissioned(log_file=str(log_path))
    profile = settings.make_profile(settings.node_id)
    script = Commissioning(Plan(torque_limit, window, settings.dt, quantum(settings.encoder_bits)))
    ctrl = Commissioner(settings, script, stop, profile.quantize)
    axis = Axis(profile, ctrl, settings.axis_name(settings.node_id), settings.feedback_timeout_ticks)
    bus_config = socketcan_config({**settings.bus, **bus_overrides}, [axis], own_ids(settings, [axis], None))
    log = TrafficLog(log_path, lockstep=lockstep)
    opened = None
    try:
        opened = bus if bus is not None else open_bus(bus_config)
        loop = make_loop(
            settings, opened, [axis], None, log, stop, bool(bus_config.get("receive_own_messages"))
        )
    except BaseException:
        log.close()
        if opened is not None and bus is None:
            opened.shutdown()
        raise
    try:
        if progress:
            loop.progress = _progress
            loop.progress_every = max(1, round(settings.rate_hz / 4))
        summary = run_loop(Run(settings, loop, log=log, source=settings_path or "defaults"))
        if progress:
            print(file=sys.stderr, flush=True)
    finally:
        if bus is None:
            shut(opened)
    result.seconds = len(script.samples) * settings.dt
    result.notes = list(summary.notes)
    if summary.error is not None:
        result.error = summary.error
    elif not script.done:
        result.error = f"stopped before the commissioning finished ({summary.stop_reason})"
    elif script.direction == -1:
        result.direction = "reversed"
        result.fix = profile.direction_fix
        result.error = (
            "the encoder counts against the torque: positive torque moved the axis to lower "
            f"positions; fix it on the drive ({profile.direction_fix}) and commission again"
        )
    else:
        result.direction = "right"
        _identified(
            result, script, settings, settings_path, overrides, bus_overrides, torque_limit, window, out
        )
    return result


def _settings(
    settings_path: str | None, overrides: dict[str, Any], torque_limit: float, window: tuple[float, float]
) -> DriveSettings:
    """The run's settings: the file's and the overrides, the torque limit given, for at most
    :data:`LONGEST_S`; refused where commissioning cannot measure."""
    controller = {**overrides.get("controller", {}), "torque_limit": torque_limit}
    settings = load_settings(settings_path, {**overrides, "controller": controller, "duration_s": LONGEST_S})
    if settings.controller.hydraulic is not None:
        raise ConfigError(
            "controller.hydraulic: the hydraulic law's input is a valve, not a torque: commissioning "
            "measures torque-driven axes only"
        )
    if settings.axes is not None:
        raise ConfigError("axes: commission one axis at a time: set node_id (--set node_id=N) and no axes")
    low, high = window
    if not low < high:
        raise ConfigError(f"--window: expected LOW < HIGH, got {low:g} {high:g}")
    return settings


def _identified(
    result: Commissioned,
    script: Commissioning,
    settings: DriveSettings,
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    torque_limit: float,
    window: tuple[float, float],
    out: Path,
) -> None:
    """What the record says of the axis, into ``result``; the settings to run it to ``out``."""
    positions, torques = script.record()
    periods = settings.controller.terms.cogging_periods  # where the user knows it
    try:
        count = quantum(settings.encoder_bits)
        terms = find_terms(positions, torques, settings.dt, count, periods, TERM_SHARE * torque_limit)
    except NotIdentifiable as exc:
        result.error = f"not identified: {exc}"
        return
    found = terms.fit
    for name in ("inertia", "viscous", "coulomb", "load", "inertia_error", "residual", "condition"):
        setattr(result, name, getattr(found, name))
    result.windows = found.windows
    result.peak_speed = found.peak_speed
    if terms.gravity is not None:
        a, b = terms.gravity  # a sin x + b cos x = m g l sin(x - x0)
        result.gravity_torque, result.gravity_offset = terms.gravity_torque, math.atan2(-b, a)
    result.cogging_periods, result.cogging_torque = terms.cogging_periods, terms.cogging_torque
    result.breakaway_torque = script.breakaway_torque
    written = commissioned_settings(
        settings_path,
        overrides,
        bus_overrides,
        settings,
        found,
        torque_limit,
        window,
        terms,
        result.breakaway_torque,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    header = _header(found, Path(result.log_file or ""), terms, result.breakaway_torque)
    out.write_text(header + yaml.safe_dump(written, sort_keys=False))
    result.settings = str(out)


def commissioned_settings(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    settings: DriveSettings,
    found: Identified,
    torque_limit: float,
    window: tuple[float, float],
    terms: FoundTerms | None = None,
    breakaway: float = math.nan,
) -> dict[str, Any]:
    """The settings file to run the axis: the commissioning's own (bus, profile, node, rate,
    encoder), with the controller and the reference from what was found (``terms``: the
    position's torques found, each turned on and started where it was measured;
    ``breakaway``: the torque it broke away at, N m, which may raise the observer's gain)."""
    base: dict[str, Any] = {}
    if settings_path is not None:
        base = yaml.safe_load(Path(settings_path).read_text()) or {}
    base = {**base, **{k: v for k, v in overrides.items() if k != "controller"}}
    if bus_overrides:
        base["bus"] = {**base.get("bus", {}), **bus_overrides}
    j = found.inertia
    low, high = window
    centre = 0.5 * (low + high)
    amplitude = 0.25 * (high - low)  # half of the window's half
    friction = max(found.coulomb, 0.0) + abs(found.load)
    if terms is not None:
        friction += terms.gravity_torque + terms.cogging_torque
    headroom = TORQUE_SHARE * torque_limit - friction
    if headroom <= 0.0:
        raise ConfigError(
            f"torque limit {torque_limit:g} N m: the friction and load found ({friction:.4g} N m) take "
            f"more than {TORQUE_SHARE:.0%} of it; give a larger one"
        )
    # the gains follow the axis (drive.core.laws.axis_bandwidth): its rate, encoder, inertia
    # and torque limit; the reference stays well inside that bandwidth
    delay = settings.make_profile(settings.node_id).command_delay
    bandwidth = axis_bandwidth(settings.dt, settings.position_step, j, torque_limit, delay)
    # and the observer's gain: raised where the axis sticks beyond its Coulomb friction
    k1 = observer_gain(bandwidth, settings.dt, settings.position_step, j, found.coulomb, breakaway)
    omega = min(math.sqrt(headroom / (j * amplitude)), REFERENCE_SHARE * bandwidth)
    # and its envelope's speed limit within the drive's own (ODrive's vel_limit), where it has one
    drive_speed = settings.drive_envelope(EnvelopeConfig()).speed_limit
    omega = min(omega, drive_speed / (SPEED_MARGIN * amplitude))
    controller = dict(base.get("controller") or {})
    for stated in ("alpha1", "alpha2", "poles"):  # replaced by the bandwidth
        controller.pop(stated, None)
    controller.update(
        {
            "bandwidth": _round(bandwidth),
            "k1": _round(k1),
            "inertia": _round(j),
            "torque_limit": torque_limit,
            "initial": "estimates",
            "initial_theta1": _round(max(found.viscous, 0.0) / j),
            "initial_theta2": _round(max(found.coulomb, 0.0) / j),
            "envelope": {
                "window": [low, high],
                "speed_limit": _round(SPEED_MARGIN * amplitude * omega),
            },
        }
    )
    asked = _terms_written(found, terms, torque_limit)
    if asked:  # estimated on from there, as the friction is
        controller["terms"] = {**(controller.get("terms") or {}), **asked}
    base["controller"] = controller
    base["reference"] = {
        "type": "sine",
        "params": {
            "amplitude": _round(amplitude),
            "frequency": _round(omega / (2 * math.pi)),
            "offset": centre,
        },
    }
    base.pop("axes", None)
    base.setdefault("duration_s", 20.0)
    # as every example file asks: without it a loaded machine made a 1 kHz run of the BLDC
    # overrun a third of its ticks (docs/timing.md); where it is not permitted, a note
    base.setdefault("realtime", {"fifo_priority": RUN_FIFO_PRIORITY})
    return base


def _terms_written(found: Identified, terms: FoundTerms | None, torque_limit: float) -> dict[str, Any]:
    """The ``terms:`` keys for what was found: a load beyond :data:`LOAD_SHARE` of the
    limit, gravity, cogging; each estimate starting at its measure, per unit inertia."""
    j = found.inertia
    out: dict[str, Any] = {}
    initial: dict[str, float] = {}
    if abs(found.load) > LOAD_SHARE * torque_limit:
        out["load"] = True
        initial["load"] = _round(found.load / j)
    if terms is not None and terms.gravity is not None:
        out["gravity"] = True
        initial["gravity_sin"], initial["gravity_cos"] = (_round(g / j) for g in terms.gravity)
    if terms is not None and terms.cogging_periods:
        out["cogging_periods"] = terms.cogging_periods
        out["cogging_harmonics"] = 1
        initial["cogging1_sin"], initial["cogging1_cos"] = (_round(c / j) for c in terms.cogging)
    if initial:
        out["initial"] = initial
    return out


def _round(value: float) -> float:
    return float(f"{value:.6g}")


def _header(
    found: Identified, log_path: Path, terms: FoundTerms | None = None, breakaway: float = math.nan
) -> str:
    said = "" if breakaway != breakaway else f", breakaway {breakaway:.4g} N m"
    if terms is not None and terms.gravity is not None:
        said += f", gravity {terms.gravity_torque:.4g} N m"
    if terms is not None and terms.cogging_periods:
        said += f", cogging {terms.cogging_torque:.4g} N m at {terms.cogging_periods} a turn"
    return (
        "# written by drive commission from the traffic in "
        f"{log_path}\n# inertia {found.inertia:.6g} kg m^2 (+- {found.inertia_error:.2%}), viscous "
        f"{found.viscous:.4g} N m s/rad, Coulomb {found.coulomb:.4g} N m, load {found.load:.4g} N m{said}; "
        f"fit residual {found.residual:.3g}, conditioning {found.condition:.3g}, {found.windows} windows\n"
    )


def _progress(loop: ControlLoop) -> None:
    ctrl = loop.axes[0].ctrl
    assert isinstance(ctrl, Commissioner)
    s = ctrl.script
    print(
        f"\rcommission: {s.phase:<10} {ctrl.sample * ctrl.dt:7.2f} s  position {ctrl.position:+10.5f} rad  "
        f"torque {ctrl.torque:+9.4g} N m",
        end="",
        file=sys.stderr,
        flush=True,
    )
