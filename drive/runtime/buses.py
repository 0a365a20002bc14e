"""``drive run`` on several buses (a settings file with ``buses:``): one loop ticks every
axis of every bus, each bus with its own port, counts and log channel.

A fault on any bus, its silence, or a frame no one trusts there stops the run, and the
safe stop sends every bus's drives their zero: the message names the bus and the axis,
and the summary what became of each zero.  The traffic log is one file; each frame's
channel is its bus's place in ``buses`` (0, 1, ...).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import can
from can.interfaces import VALID_INTERFACES

from drive.base.bus import is_emulated, is_lockstep, open_bus, shut, socketcan_config
from drive.errors import ConfigError
from drive.protocol import busload
from drive.runtime.axis import Axis
from drive.runtime.run import Run, bus_axes, make_buses_loop, own_ids
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import TrafficLog
from drive.settings.buses import BusPlan, recorded


def bus_load(plan: BusPlan, axes: list[Axis], warn: Callable[[str], None]) -> float:
    """The share of the bus its steady traffic takes (a warning where it is too much)."""
    s = plan.settings
    bitrate = float(s.bus.get("bitrate") or 1_000_000)  # unknown: assume the classic maximum
    data_bitrate = s.bus.get("data_bitrate")
    frames = axes[0].profile.frames_per_tick(s.telemetry_every)
    share = busload.load(frames, s.rate_hz, len(axes), bitrate, float(data_bitrate) if data_bitrate else None)
    said = busload.warning(share, s.rate_hz, len(axes), bitrate)
    if said is not None:
        warn(f"{plan.name}: {said}")
    return share


def run_buses(
    plans: list[BusPlan],
    source: str,
    stop: threading.Event,
    say: Callable[[str], None],
    warn: Callable[[str], None],
) -> RunSummary:
    """Open every bus and the log, run, close them all; ``say``/``warn``: the program's lines."""
    from drive.runtime.app import run_loop  # the one place a run is entered

    interfaces = [p.settings.bus.get("interface") for p in plans]
    lockstep = all(is_lockstep(i) for i in interfaces)
    plans = [BusPlan(p.name, p.settings.in_lockstep() if lockstep else p.settings) for p in plans]
    axes = bus_axes(plans)
    for i, (plan, interface) in enumerate(zip(plans, interfaces, strict=True)):
        if interface in VALID_INTERFACES:  # else opening the bus says what is wrong with it, first
            try:
                plan.settings.require_stated(is_emulated(interface))
            except ConfigError as exc:
                raise ConfigError(f"{source}: buses[{i}] ({plan.name}): {exc}") from None
    loads = [bus_load(plan, on_bus, warn) for plan, on_bus in zip(plans, axes, strict=True)]
    first = plans[0].settings
    fd = any(a.profile.fd for on_bus in axes for a in on_bus)
    log = (
        TrafficLog(first.log.file, first.log.max_bytes, fd=fd, lockstep=lockstep) if first.log.file else None
    )
    buses: list[can.BusABC] = []
    run: Run | None = None
    try:
        for plan, on_bus in zip(plans, axes, strict=True):
            s = plan.settings
            config = socketcan_config(dict(s.bus), on_bus, own_ids(s, on_bus, s.codec.telemetry))
            buses.append(open_bus(config))
        loop = make_buses_loop(plans, buses, axes, log, stop)
        loop.note = say
        run = Run(first, loop, log=log, source=source, recorded=recorded(plans))
        result = run_loop(run)
    except BaseException:
        if log is not None and run is None:  # a run closes its log itself
            log.close()
        raise
    finally:
        for bus in buses:
            shut(bus)
    result.bus_load = max(loads)
    said = [f"{p.name} {len(a)} axes, load {x:.0%}" for p, a, x in zip(plans, axes, loads, strict=True)]
    result.notes.append("buses: " + ", ".join(said))
    return result
