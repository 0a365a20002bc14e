"""From settings to a running loop and back: what ``drive run``, the demo, scripts and
tests call.  Load, connect, enable, run, stop safely, close; the summary says how it ended.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Callable
from typing import Any

import can

from drive.base.bus import HARDWARE, open_bus, socketcan_config
from drive.base.realtime import RealtimeSetup
from drive.base.timesource import SYSTEM, TimeSource
from drive.core.controller import AdaptiveController
from drive.errors import BusError, ConfigError, SafetyFault
from drive.protocol import busload
from drive.protocol.codec import Codec, TelemetryCodec
from drive.runtime import sequencer
from drive.runtime.axis import Axis
from drive.runtime.clocks import make_clock
from drive.runtime.loop import ControlLoop
from drive.runtime.port import BusFault, Port
from drive.runtime.record import Recorder
from drive.runtime.stats import RunSummary, summary
from drive.runtime.stop import arm
from drive.runtime.supervisor import Supervisor
from drive.runtime.traffic_log import LogFault, TrafficLog
from drive.settings.controller import DriveSettings, load_settings


def make_axes(settings: DriveSettings, codec: Codec) -> list[Axis]:
    axes = []
    for plan in settings.axis_plans:
        profile = settings.make_profile(plan.node_id)
        ctrl = AdaptiveController(plan.config, plan.reference, quantize=profile.quantize)
        axes.append(Axis(profile, ctrl, plan.name, settings.feedback_timeout_ticks))
    return axes


def own_ids(settings: DriveSettings, axes: list[Axis], telemetry: TelemetryCodec | None) -> set[int]:
    """The ids this controller sends: the profiles' and the telemetry's."""
    ids = {i for axis in axes for i in axis.profile.send_ids()}
    if telemetry is not None and settings.telemetry_every:
        ids |= set(telemetry.ids)
    return ids


def make_loop(
    settings: DriveSettings,
    bus: can.BusABC,
    axes: list[Axis],
    telemetry: TelemetryCodec | None = None,
    log: Callable[[can.Message], None] | None = None,
    stop: threading.Event | None = None,
    echo: bool = False,
    clock: TimeSource = SYSTEM,
) -> ControlLoop:
    """The loop of ``axes`` on ``bus``, with its supervisor; ``telemetry``: the built-in
    codec, to send the first axis's telemetry; ``echo``: the bus hands the loop its own
    frames back, so a frame on its ids cannot be told for another sender's; ``clock``: the
    time source of the port, the loop, its clock and its sequencer (a simulated one in
    tests)."""
    if telemetry is not None and settings.telemetry_every:
        _check_telemetry_ids(telemetry, axes)
    supervisor = Supervisor(
        settings.max_speed,
        settings.dt,
        settings.feedback_timeout_ticks,
        settings.e2e.window,
        settings.e2e.max_errors,
        several_axes=len(axes) > 1,
        drive_time_is_wall_time=settings.feedback_wait_s is None,
    )
    watched = () if echo else own_ids(settings, axes, telemetry)
    port = Port(bus, log, axes[0].profile.message_name, watched, clock=clock)
    return ControlLoop(port, axes, supervisor, settings.dt, telemetry, settings.telemetry_every, stop)


def _check_telemetry_ids(telemetry: TelemetryCodec, axes: list[Axis]) -> None:
    """The built-in telemetry on a drive's own ids would be frames that drive takes for its
    own (CiA 402 node 1's RPDO1 is 0x201, the telemetry's second frame): refused."""
    for axis in axes:
        p = axis.profile
        clash = sorted(set(telemetry.ids) & {*p.send_ids(), *p.receive_ids()})
        if clash:
            said = ", ".join(f"0x{i:03X} ({p.message_name(i)})" for i in clash)
            raise ConfigError(
                f"telemetry_every: the telemetry's frames would go out on {said}, an id of the "
                f"{p.name} drive {axis.name}: set telemetry_every: 0"
            )


def configure_drives(loop: ControlLoop, settings: DriveSettings) -> None:
    """What a drive needs before its start-up sequence: CiA 402 drives are set up by SDO."""
    if settings.profile == "cia402":
        from drive.runtime import canopen_setup

        canopen_setup.configure(loop, settings)


def start_drives(loop: ControlLoop, settings: DriveSettings) -> None:
    """Set the drives up (CiA 402 by SDO) and enable them; the run starts when each says so."""
    configure_drives(loop, settings)
    sequencer.enable(loop, settings.enable_timeout_s, settings.clear_faults)


def stop_drives(loop: ControlLoop) -> str:
    """The safe stop, whatever ended the run; a note if it could not be delivered."""
    for axis in loop.axes:
        axis.stopped_at = axis.heard
    return sequencer.safe_stop(loop)


def loop_summary(loop: ControlLoop, reason: str, error: str | None) -> RunSummary:
    return summary(loop.stats, loop.supervisor.counts, loop.port.counts, loop.axes, reason, error)


def run_loop(settings: DriveSettings, loop: ControlLoop, recorder: Recorder | None = None) -> RunSummary:
    """Enable, run until the duration, a stop or a fault, then stop safely; ``recorder``
    keeps the run record beside the traffic log.

    The summary's ``error`` holds what stopped the loop early (a safety fault or a bus
    failure), else ``None``.
    """
    s = settings
    ticks = None if s.duration_s is None else round(s.duration_s * s.rate_hz)
    clock = make_clock(s.clock, s.dt, s.feedback_timeout_ticks, s.enable_timeout_s, s.feedback_wait_s)
    r = s.realtime
    rt = RealtimeSetup(r.gc_freeze, r.fifo_priority, r.cpu, r.timer_slack_ns, r.lock_memory)
    error: str | None = None
    reason = ""
    arm(loop.stop)  # from here a signal asks for the safe stop
    try:
        with rt:
            start_drives(loop, s)
            if recorder is not None:
                recorder.started(loop.axes)
            clock.run(loop, ticks)
        reason = "stopped" if loop.stop.is_set() else "duration reached"
    except (SafetyFault, BusFault, LogFault) as exc:
        reason = error = str(exc)
    finally:
        note = stop_drives(loop)
        if recorder is not None:
            recorder.ended(loop.axes, reason + (f"; {note}" if note else ""))
    out = loop_summary(loop, reason + (f"; {note}" if note else ""), error)
    out.notes = rt.notes
    return out


def run_controller(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    stop: threading.Event,
    progress: bool = False,
) -> RunSummary:
    """Load the settings, open the bus and the log, run, close; ``progress``: one line on
    stdout, updated in place."""
    settings = load_settings(settings_path, overrides)
    codec = settings.codec
    axes = make_axes(settings, codec)
    bus_config = {**settings.bus, **bus_overrides}
    bitrate = float(bus_config.get("bitrate") or 1_000_000)  # unknown: assume the classic maximum
    frames = axes[0].profile.frames_per_tick(settings.telemetry_every)
    share = busload.load(frames, settings.rate_hz, len(axes), bitrate)
    warn = busload.warning(share, settings.rate_hz, len(axes), bitrate)
    if warn is not None:
        print(f"drive: warning: {warn}", file=sys.stderr)
    if settings.profile == "cia402" and settings.clock == "drive" and bus_config.get("interface") in HARDWARE:
        print(
            "drive: warning: clock: drive sends a SYNC only in answer to each TPDO1; a real CiA 402 "
            "drive wants it periodic (0x1006, 0x60C2): set clock: local",
            file=sys.stderr,
        )
    log = TrafficLog(settings.log.file, settings.log.max_bytes) if settings.log.file else None
    recorder = Recorder(log.path, settings, settings_path or "defaults") if log is not None else None
    bus_config = socketcan_config(bus_config, axes, own_ids(settings, axes, codec.telemetry))
    echo = bool(bus_config.get("receive_own_messages"))
    if echo:
        print(
            "drive: warning: receive_own_messages is on: a frame on an id this controller sends "
            "cannot be told from its own echo, so another sender there goes unseen",
            file=sys.stderr,
        )
    try:
        bus = open_bus(bus_config)
    except BaseException:
        if log is not None:
            log.close()
        raise
    try:
        loop = make_loop(settings, bus, axes, codec.telemetry, log, stop, echo)
        if progress:
            loop.progress = show_progress
            loop.progress_every = max(1, round(settings.rate_hz / 4))
        result = run_loop(settings, loop, recorder)
        if progress:
            print(flush=True)
    finally:
        try:
            bus.shutdown()
        except Exception:  # a bus that already died cannot close cleanly; nothing is left to do
            bus._is_shutdown = True  # keep python-can from trying again at exit
        finally:
            if log is not None:
                log.close()
    if log is not None:
        result.log_file = str(log.path)
        result.log_frames = log.logged
        if recorder is not None and recorder.error is not None:
            result.notes = [*result.notes, recorder.error]
        if log.error is not None:
            result.log_unlogged_frames = log.unlogged
            note = f"traffic log {log.path}: {log.error}; {log.unlogged} frames not logged"
            result.error = result.error or note
            if note not in result.stop_reason:
                result.stop_reason += f"; {note}"
    result.bus_load = share
    return result


def watch_bus(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    seconds: float | None,
    every_s: float,
) -> None:
    """``drive monitor``: the bus of the settings (command-line keys over them), listened
    to for ``seconds`` (until Ctrl-C if ``None``), the view on stdout."""
    from drive.monitor import View, run_monitor

    settings = load_settings(settings_path, overrides)
    codec = settings.codec
    axes = make_axes(settings, codec)
    config = {**settings.bus, **bus_overrides}
    bus = open_bus(config)
    try:
        view = View(axes[0].profile, codec, float(config.get("bitrate") or 1_000_000))
        with contextlib.suppress(KeyboardInterrupt):
            run_monitor(bus, view, seconds, every_s)
    except can.CanError as exc:  # the server gone, the interface down: one line, exit 1
        raise BusError(f"the CAN bus failed while listening: {exc}".splitlines()[0]) from None
    finally:
        bus.shutdown()


def clear_drive_faults(
    settings_path: str | None, overrides: dict[str, Any], bus_overrides: dict[str, Any]
) -> list[tuple[str, str]]:
    """Ask every configured drive to clear its latched fault; the axes not clear, with the
    state each reports ("" if it did not answer)."""
    settings = load_settings(settings_path, overrides)
    codec = settings.codec
    axes = make_axes(settings, codec)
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
