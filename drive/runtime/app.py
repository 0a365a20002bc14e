"""From settings to a running loop and back: what ``drive run``, the demo, scripts and
tests call.  Load, connect, enable, run, stop safely, close; the summary says how it ended.
"""

from __future__ import annotations

import contextlib
import socket
import sys
import threading
from collections.abc import Callable
from typing import Any

import can

from drive.core.controller import AdaptiveController
from drive.errors import SafetyFault
from drive.protocol import busload
from drive.protocol.codec import DEFAULT_DBC, Codec
from drive.protocol.profile import make_profile
from drive.runtime import sequencer
from drive.runtime.axis import Axis
from drive.runtime.clocks import make_clock
from drive.runtime.loop import ControlLoop
from drive.runtime.port import BusFault, Port
from drive.runtime.settings import DriveSettings, load_settings
from drive.runtime.stats import summary
from drive.runtime.supervisor import Supervisor
from drive.runtime.timing import RealtimeSetup
from drive.runtime.traffic_log import TrafficLog


def make_axes(settings: DriveSettings, codec: Codec) -> list[Axis]:
    axes = []
    for spec in settings.axis_list():
        profile = make_profile(
            settings.profile,
            codec,
            settings.encoder_bits,
            spec.node_id,
            settings.rated_torque,
            settings.command_hold_samples,
        )
        ctrl = AdaptiveController(
            settings.controller_config(controller=spec.controller),
            settings.make_reference(spec.reference),
            quantize=profile.quantize,
        )
        axes.append(Axis(profile, ctrl, "axis0" if settings.axes is None else f"node{spec.node_id}"))
    return axes


def make_loop(
    settings: DriveSettings,
    bus: can.BusABC,
    axes: list[Axis],
    telemetry: Codec | None = None,
    log: Callable[[can.Message], None] | None = None,
    stop: threading.Event | None = None,
) -> ControlLoop:
    """The loop of ``axes`` on ``bus``, with its supervisor; ``telemetry``: the built-in
    codec, to send the first axis's telemetry."""
    supervisor = Supervisor(
        settings.max_speed,
        settings.dt,
        settings.feedback_timeout_ticks,
        settings.e2e.window,
        settings.e2e.max_errors,
        several_axes=len(axes) > 1,
    )
    port = Port(bus, log, axes[0].profile.message_name)
    return ControlLoop(port, axes, supervisor, settings.dt, telemetry, settings.telemetry_every, stop)


def run_loop(settings: DriveSettings, loop: ControlLoop) -> dict[str, Any]:
    """Enable, run until the duration, a stop or a fault, then stop safely.

    ``summary["error"]`` holds what stopped the loop early (a safety fault or a bus
    failure), else ``None``.
    """
    s = settings
    ticks = None if s.duration_s is None else round(s.duration_s * s.rate_hz)
    clock = make_clock(s.clock, s.dt, s.feedback_timeout_ticks, s.enable_timeout_s, s.feedback_wait_s)
    rt = RealtimeSetup(s.realtime.gc_freeze, s.realtime.fifo_priority, s.realtime.cpu)
    error: str | None = None
    reason = ""
    try:
        with rt:
            sequencer.enable(loop, s.enable_timeout_s)
            clock.run(loop, ticks)
        reason = "stopped" if loop.stop.is_set() else "duration reached"
    except (SafetyFault, BusFault) as exc:
        reason = error = str(exc)
    finally:
        for axis in loop.axes:
            axis.stopped_at = axis.heard
        note = sequencer.safe_stop(loop)
    out = summary(
        loop.stats, loop.supervisor.counts, loop.axes, reason + (f"; {note}" if note else ""), error
    )
    out["notes"] = rt.notes
    return out


def run_controller(
    settings_path: str | None,
    overrides: dict[str, Any],
    bus_overrides: dict[str, Any],
    stop: threading.Event,
) -> dict[str, Any]:
    """Load the settings, open the bus and the log, run, close."""
    settings = load_settings(settings_path, overrides)
    codec = Codec(settings.dbc or DEFAULT_DBC, settings.roles)
    axes = make_axes(settings, codec)
    bus_config = {**settings.bus, **bus_overrides}
    bitrate = float(bus_config.get("bitrate") or 1_000_000)  # unknown: assume the classic maximum
    frames = axes[0].profile.frames_per_tick(settings.telemetry_every)
    share = busload.load(frames, settings.rate_hz, len(axes), bitrate)
    warn = busload.warning(share, settings.rate_hz, len(axes), bitrate)
    if warn is not None:
        print(f"drive: warning: {warn}", file=sys.stderr)
    try:
        bus = can.Bus(**bus_config)
    except Exception as exc:  # python-can raises many types for a bus that cannot open
        raise ConnectionError(f"cannot open the CAN bus {bus_config}: {exc}") from None
    sock = getattr(bus, "socket", None)  # python-can-remote: a TCP socket to the server
    if sock is not None and hasattr(sock, "setsockopt"):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    log = TrafficLog(settings.log.file, settings.log.max_bytes) if settings.log.file else None
    try:
        result = run_loop(settings, make_loop(settings, bus, axes, codec, log, stop))
    finally:
        try:
            bus.shutdown()
        except Exception:  # a bus that already died cannot close cleanly; nothing is left to do
            bus._is_shutdown = True  # keep python-can from trying again at exit
        finally:
            if log is not None:
                log.close()
    result["bus_load"] = share
    if log is not None:
        result["log_file"] = str(log.path)
        result["log_frames"] = log.count
    return result
