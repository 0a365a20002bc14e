"""One run of every configured axis on an open bus, assembled in one place: what ``drive
run``, ``drive demo`` and the Python API's :class:`~drive.api.Loop` all go through.

:func:`make_axes` and :func:`make_loop` build the axes and the loop (with its supervisor
and port) from the settings; a :class:`Run` of that loop sets the drives up and enables
them when entered, ticks in :meth:`Run.run`, and when left, by the end, an exception or a
signal, stops every drive safely, ends the traffic log's run record and closes the log.
:meth:`Run.summary` says how it went.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from types import TracebackType
from typing import Any

import can

from drive.base.bus import is_lockstep
from drive.base.timesource import SYSTEM, TimeSource
from drive.core.controller import AdaptiveController
from drive.errors import ConfigError, DriveError
from drive.protocol.codec import TelemetryCodec
from drive.runtime import sequencer
from drive.runtime.axis import Axis
from drive.runtime.channels import AxisSpec, Channels
from drive.runtime.clocks import make_clock
from drive.runtime.lanes import Lane
from drive.runtime.live import LiveView
from drive.runtime.loop import ControlLoop
from drive.runtime.mcap_log import McapWriter
from drive.runtime.port import Port, PortCounts
from drive.runtime.publish import McapSink, Publisher
from drive.runtime.record import Recorder
from drive.runtime.rings import ROWS, Block, TickRing, faults_bytes, ring_bytes, row_width, terms_of
from drive.runtime.stats import RunSummary, summary
from drive.runtime.stop import arm
from drive.runtime.supervisor import Supervisor
from drive.runtime.traffic_log import TrafficLog
from drive.settings.buses import BusPlan, axis_name
from drive.settings.controller import DriveSettings


def make_axes(settings: DriveSettings) -> list[Axis]:
    """One axis per configured node: its profile and controller, built from the settings."""
    axes = []
    for plan in settings.axis_plans:
        profile = settings.make_profile(plan.node_id)
        ctrl = AdaptiveController(plan.config, plan.reference, quantize=profile.quantize)
        axes.append(Axis(profile, ctrl, plan.name, settings.feedback_timeout_ticks))
    return axes


def own_ids(settings: DriveSettings, axes: list[Axis], telemetry: TelemetryCodec | None) -> set[int]:
    """The ids this controller sends, where nothing comes back on them: the profiles' (but
    an id a drive also replies on, as some MIT-mode firmware does) and the telemetry's."""
    ids = {i for axis in axes for i in set(axis.profile.send_ids()) - set(axis.profile.receive_ids())}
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
    check_fd(bus, axes)
    supervisor = make_supervisor(settings, len(axes) > 1)
    lane = make_lane(settings, bus, axes, telemetry, log, echo, clock)
    return ControlLoop(
        [lane], supervisor, settings.dt, telemetry, settings.telemetry_every, stop, is_lockstep(bus)
    )


def make_supervisor(settings: DriveSettings, several_axes: bool) -> Supervisor:
    """The judge of every axis of a loop, by the settings' bounds (one bus's, or the shared
    keys of several)."""
    return Supervisor(
        settings.max_speed,
        settings.dt,
        settings.feedback_timeout_ticks,
        settings.e2e.window,
        settings.e2e.max_errors,
        several_axes=several_axes,
        drive_time_is_wall_time=settings.drive_time_is_wall_time,
    )


def make_lane(
    settings: DriveSettings,
    bus: can.BusABC,
    axes: list[Axis],
    telemetry: TelemetryCodec | None = None,
    log: Callable[[can.Message], None] | None = None,
    echo: bool = False,
    clock: TimeSource = SYSTEM,
    name: str = "",
    index: int | None = None,
) -> Lane:
    """The port and the axes of ``bus``; ``index``: its place among several buses (None:
    the only one), which its frames' channel in the log says."""
    watched = () if echo else own_ids(settings, axes, telemetry)
    port = Port(bus, log, axes[0].profile.message_name, watched, clock=clock, channel=index)
    bitrate = float(settings.bus.get("bitrate") or 1e6)  # a socketcand bus does not say: CAN's top rate
    data_ratio = bitrate / float(settings.bus.get("data_bitrate") or bitrate)
    return Lane(port, axes, bitrate, name, index or 0, data_ratio)


def bus_axes(plans: list[BusPlan]) -> list[list[Axis]]:
    """Each bus's axes, named by their bus (``left.node1``), so that every name is one axis's."""
    out = []
    for plan in plans:
        axes = make_axes(plan.settings)
        for axis, p in zip(axes, plan.settings.axis_plans, strict=True):
            axis.name = axis_name(plan.settings, p.node_id, plan.name)
        out.append(axes)
    return out


def make_buses_loop(
    plans: list[BusPlan],
    buses: list[can.BusABC],
    axes: list[list[Axis]],
    log: Callable[[can.Message], None] | None = None,
    stop: threading.Event | None = None,
    echo: bool = False,
    clock: TimeSource = SYSTEM,
) -> ControlLoop:
    """One loop over ``buses``, each with the axes its plan names; the first bus carries
    the built-in telemetry, where its settings ask for it."""
    first = plans[0].settings
    lanes: list[Lane] = []
    for i, (plan, bus, on_bus) in enumerate(zip(plans, buses, axes, strict=True)):
        check_fd(bus, on_bus)
        telemetry = plan.settings.codec.telemetry if i == 0 else None
        lanes.append(make_lane(plan.settings, bus, on_bus, telemetry, log, echo, clock, plan.name, i))
    supervisor = make_supervisor(first, True)
    lockstep = all(is_lockstep(bus) for bus in buses)
    return ControlLoop(
        lanes, supervisor, first.dt, first.codec.telemetry, first.telemetry_every, stop, lockstep
    )


FD_PROTOCOLS = (can.CanProtocol.CAN_FD, can.CanProtocol.CAN_FD_NON_ISO)


def check_fd(bus: can.BusABC, axes: list[Axis]) -> None:
    """A profile whose frames are CAN FD needs a bus that carries them."""
    fd = [a.profile.name for a in axes if a.profile.fd]
    # python-can-remote's bus carries FD frames but reports CAN_20; the emulator's server
    # says in its channel info whether its bus is FD
    remote_fd = type(bus).__name__ == "RemoteBus" and "(CAN FD)" in str(bus.channel_info)
    if fd and bus.protocol not in FD_PROTOCOLS and not remote_fd:
        raise ConfigError(
            f"profile {fd[0]} speaks CAN FD, and the bus ({bus.channel_info}) is classic CAN: "
            "open it with fd: true (and data_bitrate, 5000000 for moteus)"
        )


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
    """Hear the bus for another master, set the drives up (CiA 402 by SDO) and enable
    them; the run starts when each says so."""
    sequencer.listen(loop, settings.listen_s)
    configure_drives(loop, settings)
    sequencer.enable(loop, settings.enable_timeout_s, settings.clear_faults)


def stop_drives(loop: ControlLoop) -> sequencer.StopOutcome:
    """The safe stop, whatever ended the run, and what became of its zero torque."""
    for axis in loop.axes:
        axis.stopped_at = axis.newest_trusted_sample
    return sequencer.safe_stop(loop)


def loop_summary(loop: ControlLoop, reason: str, error: str | None) -> RunSummary:
    """The summary of ``loop`` as it stands, ended by ``reason`` (``error``: a fault's)."""
    out = summary(loop.stats, loop.supervisor.counts, port_counts(loop), loop.axes, reason, error)
    several = len(loop.axes) > 1
    out.notes += [f"{a.name}: {n}" if several else n for a in loop.axes for n in a.profile.notes()]
    if loop.late_for_window:
        out.notes.append(
            f"{loop.late_for_window} ticks' commands went out later than {loop.cycle_window:g} of the "
            "period after the SYNC, outside the drive's sync window 0x1007: it held its last command"
        )
    return out


def port_counts(loop: ControlLoop) -> PortCounts:
    """The ports' counts, every bus's summed (each bus's own: :func:`bus_counts`)."""
    if len(loop.lanes) == 1:
        return loop.port.counts
    out = PortCounts()
    for lane in loop.lanes:
        c = lane.port.counts
        out.error_frames += c.error_frames
        out.bus_errors.update(c.bus_errors)
        out.send_retries += c.send_retries
        out.send_failures += c.send_failures
        out.untrusted_timestamps += c.untrusted_timestamps
        out.extended_frames += c.extended_frames
    return out


def _both(
    first: Callable[[can.Message], None] | None, second: Callable[[can.Message], None]
) -> Callable[[can.Message], None]:
    """The port's log hook handing each frame to ``first`` (the traffic log), then ``second``."""
    if first is None:
        return second

    def both(msg: can.Message) -> None:
        first(msg)
        second(msg)

    return both


class Run:
    """The run of ``loop`` (:func:`make_loop` of ``settings``); ``log``: its traffic log, if
    it has one, which the run closes; ``source``: how the run record names the settings;
    ``live``: a live view (:class:`~drive.runtime.live.LiveView`), which the run closes;
    ``recorded``: the settings as the run record keeps them, where not ``settings``'s own.
    An MCAP log and a live view get the decoded channels (:mod:`drive.runtime.channels`)."""

    def __init__(
        self,
        settings: DriveSettings,
        loop: ControlLoop,
        *,
        log: TrafficLog | None = None,
        source: str = "settings",
        live: LiveView | None = None,
        recorded: dict[str, Any] | None = None,
    ) -> None:
        s = self.settings = settings
        self.loop = loop
        self.axes = loop.axes
        self.log = log
        self.recorder = Recorder(log.path, s, source, recorded) if log is not None else None
        self.live = live
        self.publisher = self._publisher(live)
        self.clock = make_clock(
            s.clock, s.dt, s.feedback_timeout_ticks, s.enable_timeout_s, s.feedback_wait_s
        )
        self.reason = "not started"
        self.error: str | None = None
        self.log_closed = False
        self.stopped: sequencer.StopOutcome | None = None

    def _publisher(self, live: LiveView | None) -> Publisher | None:
        """The rings the tick writes the decoded channels into, where an MCAP log or a live
        view takes them; the MCAP log's thread (the live view reads them in its process)."""
        log, loop = self.log, self.loop
        mcap = log is not None and isinstance(log.current(), McapWriter)
        clock = loop.clock
        if live is not None:
            loop.ring, frames = live.rings(self.axes, clock)
            for lane in loop.lanes:  # every frame in and out, to the view
                lane.port.log = _both(lane.port.log, frames.add)
        elif mcap:
            terms = terms_of(self.axes)
            loop.ring = TickRing(
                self.axes, Block(ring_bytes(row_width(terms), ROWS) + faults_bytes(len(terms)))
            )
        if not mcap or log is None or loop.ring is None:
            return None
        ring = loop.ring
        specs = [AxisSpec.of(a) for a in self.axes]
        channels = Channels(specs, self.settings.dt, round(clock.wall() * 1e9) - clock.ns(), ring.faults.get)
        publisher = Publisher(ring, channels, [McapSink(log.current, channels.schemas())])
        if log.lockstep and isinstance(ring, TickRing):  # no deadline: no row lost either
            ring.reader = publisher
        return publisher

    def _metadata(self, name: str, values: dict[str, object]) -> None:
        writer = self.log.current() if self.log is not None else None
        if isinstance(writer, McapWriter):
            try:
                writer.metadata(name, values)
            except Exception as exc:  # as a failed frame write: the traffic log says it
                self.log.error = self.log.error or f"writing failed: {type(exc).__name__}: {exc}"  # type: ignore[union-attr]

    def __enter__(self) -> Run:
        arm(self.loop.stop)  # from here a signal asks for the safe stop
        if self.publisher is not None:
            self.publisher.start()
        try:
            start_drives(self.loop, self.settings)
            if self.recorder is not None:
                self.recorder.started(self.axes)
                record = self.recorder.record
                self._metadata("settings", {"settings": record.settings, "source": record.source})
        except BaseException as exc:  # no __exit__ follows a failed __enter__: stop here
            self.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self.reason = "enabled"
        return self

    def run(self, ticks: int | None) -> None:
        """Tick ``ticks`` times (``None``: until ``stop``); a fault is raised after it is noted."""
        try:
            self.clock.run(self.loop, ticks)
        except DriveError as exc:
            self.reason = self.error = str(exc)
            raise
        self.reason = "stopped" if self.loop.stop.is_set() else "duration reached"

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is not None and self.error is None:
            self.reason = self.error = str(exc) if isinstance(exc, DriveError) else f"{kind.__name__}: {exc}"
        try:
            if isinstance(exc, sequencer.AnotherMaster):  # the drive is the other master's: no stop of ours
                self.stopped = sequencer.StopOutcome(True, False, sequencer.LEFT_ALONE)
            else:
                self.stopped = stop_drives(self.loop)
            if not self.stopped.delivered:
                self.reason += f"; {self.stopped.text}"
            if self.recorder is not None:
                self.recorder.ended(self.axes, self.reason)
        finally:
            self.loop.close()
            if self.loop.ring is not None:
                self.loop.ring.final(self.loop)  # the states the drives ended in
            if self.publisher is not None:
                self.publisher.close()
            if self.live is not None:
                self.live.close()
            if self.recorder is not None:
                self._metadata("run", self.recorder.record.__dict__)
            self._metadata("summary", self._stop_summary().as_dict())
            if self.log is not None:
                self.log.close()
                self.log_closed = True

    def _stop_summary(self) -> RunSummary:
        out = loop_summary(self.loop, self.reason, self.error)
        if self.stopped is not None:
            out.zero_torque = self.stopped.text
        return out

    def summary(self) -> RunSummary:
        """Timings, what was refused or lost, estimates; once the run is left, what the
        traffic log holds (and why not all, where it failed)."""
        out = loop_summary(self.loop, self.reason, self.error)
        if self.stopped is not None:
            out.zero_torque = self.stopped.text
        log = self.log
        if log is None or not self.log_closed:
            return out
        out.log_file = str(log.path)
        out.log_frames = log.logged
        if self.recorder is not None and self.recorder.error is not None:
            out.notes = [*out.notes, self.recorder.error]
        if log.error is not None:
            out.log_unlogged_frames = log.unlogged
            note = f"traffic log {log.path}: {log.error}; {log.unlogged} frames not logged"
            out.error = out.error or note
            if note not in out.stop_reason:
                out.stop_reason += f"; {note}"
        return out
