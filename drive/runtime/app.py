"""The controller's commands from settings to bus and back: ``drive run`` (and the demo
through it), ``drive monitor`` and ``drive clear-fault``.  Load, connect, run the
assembled :class:`~drive.runtime.run.Run`, close; the summary says how it ended.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from typing import Any

import can
from can.interfaces import VALID_INTERFACES

from drive.base.bus import HARDWARE, is_emulated, is_lockstep, open_bus, shut, socketcan_config
from drive.base.realtime import RealtimeSetup
from drive.errors import BusError, BusFault, ConfigError, SafetyFault
from drive.protocol import busload
from drive.protocol.states import DriveState
from drive.runtime import sequencer
from drive.runtime.axis import Axis
from drive.runtime.live import LiveView
from drive.runtime.loop import ControlLoop
from drive.runtime.run import Run, configure_drives, make_axes, make_loop, own_ids
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import LogFault, TrafficLog
from drive.settings.buses import BusPlan, axis_name, bus_named, several_buses
from drive.settings.controller import DriveSettings, load_settings


def run_loop(run: Run) -> RunSummary:
    """Enable, run until the duration, a stop or a fault, then stop safely, under the
    settings' real-time set-up.

    The summary's ``error`` holds what stopped the loop early (a safety fault, a bus
    failure, a log that could not be written), else ``None``.
    """
    s = run.settings
    ticks = None if s.duration_s is None else round(s.duration_s * s.rate_hz)
    r = s.realtime
    rt = RealtimeSetup(r.gc_freeze, r.fifo_priority, r.cpu, r.timer_slack_ns, r.lock_memory)
    with rt:
        try:
            with run:
                run.run(ticks)
        except (SafetyFault, BusFault, LogFault):
            pass  # the run noted it: its summary says it
    out = run.summary()
    out.notes = [*rt.notes, *out.notes]
    return out


def _say(text: str) -> None:
    print(f"drive: {text}", file=sys.stderr, flush=True)


def _warn(text: str) -> None:
    print(f"drive: warning: {text}", file=sys.stderr)


def run_controller(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    stop: threading.Event,
    progress: bool = False,
) -> RunSummary:
    """Load the settings, open the bus and the log, run, close; ``progress``: one line on
    stdout, updated in place."""
    plans = several_buses(settings_path, overrides)
    if plans is not None:
        return _run_buses(plans, settings_path, bus_overrides, stop)
    settings = load_settings(settings_path, overrides)
    bus_config = {**settings.bus, **bus_overrides}
    interface = bus_config.get("interface")
    settings = settings.in_lockstep() if is_lockstep(interface) else settings
    axes = make_axes(settings)
    if interface in VALID_INTERFACES:  # else opening the bus says what is wrong with it, first
        settings.require_stated(is_emulated(interface))
    bitrate = float(bus_config.get("bitrate") or 1_000_000)  # unknown: assume the classic maximum
    frames = axes[0].profile.frames_per_tick(settings.telemetry_every)
    data_bitrate = bus_config.get("data_bitrate")
    share = busload.load(
        frames, settings.rate_hz, len(axes), bitrate, float(data_bitrate) if data_bitrate else None
    )
    warn = busload.warning(share, settings.rate_hz, len(axes), bitrate)
    if warn is not None:
        _warn(warn)
    if settings.profile == "cia402" and settings.clock == "drive" and bus_config.get("interface") in HARDWARE:
        _warn(
            "clock: drive sends a SYNC only in answer to each TPDO1; a real CiA 402 drive wants it "
            "periodic (0x1006, 0x60C2): set clock: local"
        )
    bus_config = socketcan_config(bus_config, axes, own_ids(settings, axes, settings.codec.telemetry))
    echo = bool(bus_config.get("receive_own_messages"))
    if echo:
        _warn(
            "receive_own_messages is on: a frame on an id this controller sends cannot be told "
            "from its own echo, so another sender there goes unseen"
        )
    fd = any(a.profile.fd for a in axes)
    live = open_live(settings.log.foxglove, axes, settings.dt, settings.log.foxglove_idle)
    try:
        log = (
            TrafficLog(settings.log.file, settings.log.max_bytes, fd=fd, lockstep=is_lockstep(interface))
            if settings.log.file
            else None
        )
    except BaseException:
        if live is not None:
            live.close()
        raise
    try:
        bus = open_bus(bus_config)
    except BaseException:
        _close(log, live)
        raise
    try:
        try:
            loop = make_loop(settings, bus, axes, settings.codec.telemetry, log, stop, echo)
        except BaseException:
            _close(log, live)
            raise
        run = Run(settings, loop, log=log, source=settings_path or "defaults", live=live)
        loop.note = _say
        if progress:
            loop.progress = show_progress
            loop.progress_every = max(1, round(settings.rate_hz / 4))
        result = run_loop(run)
        if progress:
            print(flush=True)
    finally:
        shut(bus)
    result.bus_load = share
    return result


def _run_buses(
    plans: list[BusPlan], path: str | None, bus_overrides: dict[str, Any], stop: threading.Event
) -> RunSummary:
    if bus_overrides:
        raise ConfigError(f"{path}: buses: each names its own bus; -i/-c/-b are for one")
    from drive.runtime.buses import run_buses

    return run_buses(plans, path or "defaults", stop, _say, _warn)


def open_live(address: str | None, axes: list[Axis], dt: float, idle: bool) -> LiveView | None:
    """The live view's server, before anything touches the bus (a port in use: one line)."""
    return None if address is None else LiveView.serve(address, axes, dt, _say, _warn, idle)


def _close(log: TrafficLog | None, live: LiveView | None) -> None:
    if log is not None:
        log.close()
    if live is not None:
        live.close()


def watch_bus(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    seconds: float | None,
    every_s: float,
    log: str | None = None,
    axis: str | None = None,
) -> None:
    """``drive monitor``: the bus of the settings (command-line keys over them), listened
    to for ``seconds`` (until Ctrl-C if ``None``), the view of ``axis`` (default: the first)
    on stdout; with ``log``, that traffic log played through the view instead, at its own
    pace.  Settings of several buses (``buses:``): the bus the axis's name says
    (``leg1.node2``), and in a log, that bus's channel alone."""
    from drive.monitor import View, play_log, run_monitor

    settings, channel, on = _watched(settings_path, overrides, axis)
    specs = settings.axis_list()
    names = [axis_name(settings, a.node_id, on) for a in specs]
    if axis is not None and axis not in names and axis != on:
        raise ConfigError(f"{settings_path}: no axis {axis!r}; expected one of {', '.join(names)}")
    config = {**settings.bus, **bus_overrides}
    bitrate = float(config.get("bitrate") or 1_000_000)
    # a lockstep run's log: its stamps are the programs' pace, not the drive's
    played = settings.in_lockstep() if log is not None and is_lockstep(config.get("interface")) else settings
    profile = played.make_profile(specs[names.index(axis) if axis in names else 0].node_id)
    if log is not None:
        from drive.tuning.traffic import on_channel, open_log

        frames = open_log(log) if channel is None else on_channel(open_log(log), channel)
        play_log(frames, View(profile, settings.codec, bitrate), every_s)
        return
    bus = open_bus(config)
    try:
        view = View(profile, settings.codec, bitrate)
        with contextlib.suppress(KeyboardInterrupt):
            run_monitor(bus, view, seconds, every_s)
    except can.CanError as exc:  # the server gone, the interface down: one line, exit 1
        raise BusError(f"the CAN bus failed while listening: {exc}".splitlines()[0]) from None
    finally:
        bus.shutdown()


def _watched(
    settings_path: str | None, overrides: dict[str, Any], axis: str | None
) -> tuple[DriveSettings, int | None, str]:
    """The settings an axis is watched with, and on several buses its bus's channel (in a
    log of them) and name (None, "": one bus)."""
    plans = several_buses(settings_path, overrides)
    if not plans:
        return load_settings(settings_path, overrides), None, ""
    i = bus_named(plans, axis)
    if i is None:
        raise ConfigError(
            f"{settings_path}: no bus {str(axis).split('.', 1)[0]!r} for axis {axis!r}; expected an axis of "
            + ", ".join(p.name for p in plans)
        )
    return plans[i].settings, i, plans[i].name


def clear_drive_faults(
    settings_path: str | None, overrides: dict[str, Any], bus_overrides: dict[str, Any]
) -> list[tuple[str, DriveState | None]]:
    """Ask every configured drive to clear its latched fault; the axes not clear, with the
    state each reports (None if it did not answer)."""
    settings = load_settings(settings_path, overrides)
    axes = make_axes(settings)
    config = socketcan_config({**settings.bus, **bus_overrides}, axes, own_ids(settings, axes, None))
    bus = open_bus(config)
    try:
        loop = make_loop(settings, bus, axes, echo=bool(config.get("receive_own_messages")))
        configure_drives(loop, settings)
        return sequencer.clear_fault(loop, settings.enable_timeout_s)
    finally:
        bus.shutdown()


def show_progress(loop: ControlLoop) -> None:
    axis = loop.axes[0]
    obs = axis.ctrl.observer
    t = axis.ctrl.sample * axis.ctrl.dt
    print(
        f"\r{t:8.2f} s  ticks {loop.stats.ticks:>8}  th1hat {obs.theta1_hat:8.4f}  "
        f"th2hat {obs.theta2_hat:8.4f}  overruns {loop.stats.overruns:>5}  lost {axis.samples_lost:>5}",
        end="",
        flush=True,
    )
