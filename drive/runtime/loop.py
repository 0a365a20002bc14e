"""The tick: positions in, one controller step per axis, commands out.

Frames are taken in by :meth:`ControlLoop.handle`: each axis's profile turns them into
events, the supervisor judges them, and every valid position is observed at once at its
drive sample.  A tick answers the newest position of each axis; positions that queued up
behind it (after a stall of the loop) were observed but are never answered, since the
drive would refuse answers to old samples.  Telemetry (of the first axis) goes after the
commands, so it never delays them.  The axes may be on several buses, each a
:class:`~drive.runtime.lanes.Lane` with its own port; one tick answers them all.  Clocks
(:mod:`drive.runtime.clocks`) decide when a tick happens; the sequencer
(:mod:`drive.runtime.sequencer`) enables and stops.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import can

from drive.base.canid import EXTENDED, said
from drive.core.timeline import ForeignCommand
from drive.errors import ConfigError, FrameError, SafetyFault
from drive.protocol.busload import nominal_bits
from drive.protocol.codec import Telemetry, TelemetryCodec
from drive.protocol.profile import Event, Frame, Position, State
from drive.runtime.axis import Axis
from drive.runtime.lanes import AnyLane, Lane
from drive.runtime.port import Port
from drive.runtime.rings import TickRing
from drive.runtime.stats import STALL_NS, LoopStats
from drive.runtime.supervisor import Supervisor, torque_tolerance

# a drive that takes commands in a window after each cycle frame (CiA 402's SYNC) holds its
# last one where ours came after the window: late from this loop, or held up on their way
HELD_OLDER = (
    ", or did ours come after the drive's window behind the SYNC (0x1007), held up by a gateway or "
    "a loaded host, so that it held an older one"
)
PACE_SEEN_S = 0.2  # of drive samples timed against the wall clock before bus time may witness a gap


class ControlLoop:
    """One controller per axis, on one bus or several (``lanes``, each bus's port and axes).

    ``telemetry``, the built-in DBC's codec, encodes the first axis's telemetry frames
    (``telemetry_every`` answered samples apart, on its bus); ``None`` sends none.
    ``lockstep``: every bus is a lockstep peer (see :class:`~drive.runtime.lanes.AnyLane`).
    """

    def __init__(
        self,
        lanes: list[Lane],
        supervisor: Supervisor,
        dt: float,
        telemetry: TelemetryCodec | None = None,
        telemetry_every: int = 0,
        stop: threading.Event | None = None,
        lockstep: bool = False,
    ) -> None:
        axes = [axis for lane in lanes for axis in lane.axes]
        if not axes or not all(lane.axes for lane in lanes):
            raise ConfigError("no axis to control" + (" on a bus" if axes else ""))
        self.lanes = lanes
        # the port of the frame received last (its times are the clocks'), the first bus's
        # until one comes; with one bus, that bus's
        self.port = lanes[0].port
        self.clock = self.port.clock  # the one time source of the loop, its clocks and sequencer
        self.axes = axes
        self._any = AnyLane(lanes, self.clock.ns, lockstep) if len(lanes) > 1 else None
        self.supervisor = supervisor
        self.telemetry = telemetry if telemetry_every else None
        self.telemetry_every = telemetry_every
        self.stop = stop or threading.Event()
        self.stats = LoopStats()
        self.dt_ns = round(1e9 * dt)
        self.progress: Callable[[ControlLoop], None] | None = None  # called every progress_every ticks
        self.progress_every = 250
        self.note: Callable[[str], None] | None = None  # told what the start-up waits for
        self.ring: TickRing | None = None  # each tick's numbers, for the decoded channels
        self.cycle = any(lane.cycle for lane in lanes)  # a bus has periodic frames (a SYNC)
        # on its own clock, the loop opens each period with the cycle frames and answers
        # within this share of it (LocalClock sets cycle_first); 0: commands, then the cycle
        windows = [a.profile.cycle_window for a in axes if a.profile.cycle_window]
        self.cycle_window = min(windows) if self.cycle and windows else 0.0
        self.window_ns = round(self.cycle_window * self.dt_ns)  # that share of the period, ns
        self.cycle_first = False
        self.cycle_at = 0  # when send_cycle() last sent them (monotonic ns)
        self.late_for_window = 0  # ticks whose commands went out after that window
        self._next_cycle = 0  # when wait() sends them next (monotonic ns)
        self._dt = dt

    # --- frames in ---------------------------------------------------------------------

    def handle(self, msg: can.Message, lane: Lane | None = None) -> None:
        """Take in one received frame, from ``lane``'s bus (default: the first)."""
        if lane is None:
            lane = self.lanes[0]
        if msg.is_error_frame or msg.is_remote_frame:  # the port counted and judged error frames
            return
        if msg.is_extended_id and not lane.extended:  # someone else's, whatever its low bits
            self._other(msg, lane)
            return
        for axis in lane.axes:
            try:
                event = axis.profile.handle(msg)
            except FrameError as exc:
                arb = msg.arbitration_id
                try:
                    self.supervisor.refused(axis.name, arb | lane.key, axis.profile.message_name(arb), exc)
                except SafetyFault as fault:  # a stream that failed its checks: who had the bus?
                    raise SafetyFault(f"{fault}{self.busiest(axis.t_rx, [axis])}") from None
                return
            if axis.profile.answers:  # a state machine's answer (CiA 402 start-up)
                for arb, data in axis.profile.outbox():
                    lane.port.send(arb, data)
            if event is not None:
                self.supervisor.accepted(msg.arbitration_id | lane.key)
                self._event(axis, event)
                return
        self._other(msg, lane)

    def _other(self, msg: can.Message, lane: Lane) -> None:
        """A frame of no axis's: its bits counted by id until the next valid position, so
        that a silence can say who had the bus meanwhile."""
        key = msg.arbitration_id | (EXTENDED if msg.is_extended_id else 0)
        bits = nominal_bits(len(msg.data), msg.is_extended_id, msg.is_fd, msg.bitrate_switch, lane.data_ratio)
        others = lane.others
        others[key] = others.get(key, 0) + bits

    def busiest(self, since_ns: int, axes: list[Axis] | None = None) -> str:
        """Who had the bus of ``axes`` (default: every bus) since its last position (before
        any: since ``since_ns``, monotonic), where one id took most of it: the words a
        feedback timeout adds; "" otherwise."""
        lanes = self.lanes if axes is None else [self.lanes[i] for i in sorted({a.lane for a in axes})]
        for lane in lanes:
            said = self._busiest(lane, since_ns)
            if said:
                return f"{said} ({lane.name})" if len(self.lanes) > 1 else said
        return ""

    def _busiest(self, lane: Lane, since_ns: int) -> str:
        if not lane.others:
            return ""
        key, bits = max(lane.others.items(), key=lambda kv: kv[1])
        # over the time they were counted in: since the bus's last position (another axis's, on
        # a bus of several, may be later than the silent one's), else since ``since_ns``
        start = lane.others_since or since_ns
        span = max(1_000_000, self.clock.ns() - start) * 1e-9  # 1 ms at least
        share = bits / (span * lane.bitrate)
        if share < 0.5:
            return ""
        ours = min((arb for axis in lane.axes for arb in axis.profile.send_ids()), default=0x7FF)
        why = (
            "a lower id wins every arbitration, so no frame of ours or the drive's gets through"
            if not key & EXTENDED and key < ours
            else f"ours (from {said(ours)}) outrank it, so the drive, or what carries its frames, "
            "fell behind under that load"
        )
        return (
            f": the bus is saturated by id {said(key)}{' (29-bit)' if key & EXTENDED else ''}, "
            f"{100 * min(share, 1.0):.0f} % of a {lane.bitrate / 1e3:g} kbit/s bus meanwhile: {why}"
        )

    def _event(self, axis: Axis, event: Event) -> None:
        if isinstance(event, State):
            self._state(axis, event)
            return
        if event.state is not None:
            self._state(axis, event.state)
        if not self.supervisor.running:
            axis.pending = event  # the newest before the run starts is its first
            if axis.profile.placed_by_arrival:
                axis.arrivals.append(self.port.t_rx)
            return
        self.observe(axis, event)

    def observe(self, axis: Axis, event: Position) -> None:
        """Place a valid position at its drive sample, check it, and step the observer."""
        sample = axis.place(event)
        if axis.sample is not None:
            gap = sample - axis.sample
            bus_s = self._since(axis) if gap > self.supervisor.max_gap else None  # only a gap needs it
            self.supervisor.position(axis.name, gap, event.value - axis.ctrl.position, bus_s)
        try:
            axis.observe(event, sample)
        except ForeignCommand as exc:
            raise SafetyFault(f"{exc}: another sender on the bus?" + self._which(axis)) from None
        axis.t_rx = self.port.t_rx  # the port the position came on
        lane = self.lanes[axis.lane]
        if lane.others:
            lane.others.clear()
        lane.others_since = axis.t_rx
        if axis.first is None:
            axis.first = (sample, axis.t_rx)
        # only a position that passed every check
        axis.newest_trusted_sample = max(axis.newest_trusted_sample, sample)

    def _state(self, axis: Axis, state: State) -> None:
        axis.state = state.state
        axis.fault = state.fault
        if state.applied_torque is not None:
            axis.applied = state.applied_torque
        sup = self.supervisor
        sup.state(axis.name, state)
        if sup.running and state.applied_torque is not None:
            profile = axis.profile
            if state.commanded is not None:  # the profile knows the command held over it
                expected: float | None = state.commanded
            elif state.sample is None:  # the protocol does not say over which sample: a recent command
                # within a step, else the nearest (a measurement's noise, not the newer, decides)
                tol = torque_tolerance(profile.quantum, state.applied_torque)
                expected = axis.nearest_command(
                    state.applied_torque, tol, profile.reports_among, profile.measured_band
                )
            else:
                gap = state.sample - (axis.sample if axis.sample is not None else state.sample)
                bus_s = self._since(axis) if gap > sup.max_gap else None  # only a gap needs it
                sup.silent_since(axis.name, axis.sample, state.sample, bus_s)
                expected = axis.timeline.reported(state.sample - 1)
            if expected is not None:
                sup.applied(
                    axis.name,
                    expected,
                    state.applied_torque,
                    axis.ctrl.limit,
                    profile.quantum,
                    profile.measured_band,
                    profile.clamps,
                    state.settling_from,
                    HELD_OLDER if profile.cycle_window else "",
                )
        if state.sample is not None:
            # only a status that passed every check
            axis.newest_trusted_sample = max(axis.newest_trusted_sample, state.sample)

    def _since(self, axis: Axis) -> float | None:
        """Seconds of bus time since the axis's last position arrived, where the drive's
        samples have been passing at the wall clock's pace (else None: a lockstep peer,
        whose samples pass at the programs' pace, lets bus time witness nothing)."""
        if not axis.t_rx or axis.first is None or axis.sample is None:
            return None
        first_sample, first_t = axis.first
        wall = (axis.t_rx - first_t) * 1e-9
        if wall < PACE_SEEN_S:
            return None
        pace = (axis.sample - first_sample) * self._dt / wall
        if not 0.8 <= pace <= 1.25:  # a drive on its own clock keeps the wall's pace closely
            return None
        return (self.lanes[axis.lane].port.t_rx - axis.t_rx) * 1e-9

    def _which(self, axis: Axis) -> str:
        return f" ({axis.name})" if len(self.axes) > 1 else ""

    def receive(self, timeout: float) -> bool:
        """Handle one frame, waiting up to ``timeout``; False if none came."""
        if self._any is None:
            msg = self.port.recv(timeout)
            if msg is None:
                return False
            self.handle(msg)
            return True
        got = self._any.next(timeout)
        if got is None:
            return False
        lane, msg = got
        self.port = lane.port
        self.handle(msg, lane)
        return True

    def close(self) -> None:
        """The threads that read a bus for the loop, where it has any, stopped."""
        if self._any is not None:
            self._any.close()

    def port_of(self, axis: Axis) -> Port:
        """The port of the bus ``axis`` is on."""
        return self.lanes[axis.lane].port

    def set_feeding(self, frames: Callable[[Axis], list[Frame]] | None) -> None:
        """Each bus's frames that feed its drives' watchdogs once a period while the
        start-up waits (``frames`` of each axis; None: no more)."""
        for lane in self.lanes:
            lane.feeding = [] if frames is None else [f for axis in lane.axes for f in frames(axis)]

    def wait(self, timeout: float) -> bool:
        """:meth:`receive` between runs of ticks (start-up, stop): the bus's cycle frames go
        out every period meanwhile, so a drive clocked by SYNC keeps answering, and so do
        the frames that feed a drive's watchdog while the start-up waits (:attr:`feeding`)."""
        if self.cycle or self._feeding():
            now = self.clock.ns()
            if now >= self._next_cycle:
                self.send_cycle()
            timeout = min(timeout, (self._next_cycle - now) * 1e-9)
        return self.receive(max(0.0, timeout))

    def _feeding(self) -> bool:
        for lane in self.lanes:  # noqa: SIM110  # not any() of a generator: every wait
            if lane.feeding:
                return True
        return False

    def _window(self, after_ns: int) -> None:
        """This tick's commands went out ``after_ns`` after the SYNC: after the drive's
        window, the drive discards them and holds older ones; within its first half, they
        surely came in time (the SYNC and the commands both cross the bus to the drive)."""
        window = self.window_ns
        if after_ns > window:
            self.late_for_window += 1
        surely = after_ns <= 0.5 * window
        tick = self.stats.ticks
        for axis in self.axes:
            if axis.answered_in == tick:  # it answered in this tick
                axis.since_in_window = 0 if surely else axis.since_in_window + 1

    def send_cycle(self) -> None:
        """Every bus's frames of the period: what feeds its drives (the start-up), its cycle
        frames, and what goes right after them (the stop)."""
        for lane in self.lanes:
            for arb, data in lane.feeding:
                lane.port.send(arb, data)
        # before the SYNC goes out, not after: a thread switched away between the two would
        # date it late, and a command later than the drive's window would pass for one in it
        self.cycle_at = self.clock.ns()
        for lane in self.lanes:
            self._send_cycle(lane)
            for arb, data in lane.after_cycle:
                lane.port.send(arb, data)
        self._next_cycle = self.cycle_at + self.dt_ns

    def _send_cycle(self, lane: Lane) -> None:
        """A bus's cycle frames, each stamp told to its profiles (a SYNC counts the drive's time)."""
        port = lane.port
        for arb, data in lane.cycle:
            t = port.send(arb, data)
            for profile in lane.profiles:
                profile.cycle_sent(arb, t)
        if lane.periodic:
            lane.cycles += 1
            for every, (arb, data) in lane.periodic:
                if lane.cycles % every == 0:
                    port.send(arb, data)

    def drain(self) -> None:
        """Handle every frame already waiting."""
        while self.receive(0.0):
            pass

    def every_axis_awaits_answer(self) -> bool:
        """Whether each axis has a position observed and not answered yet: the tick is due."""
        for axis in self.axes:  # noqa: SIM110  # not all() of a generator: a few times a tick
            if not axis.awaiting_answer:
                return False
        return True

    # --- the tick ----------------------------------------------------------------------

    def tick(self, t_in: int, late_ns: int = 0, t_start: int | None = None) -> None:
        """Answer every axis that has a fresh position; ``t_in``: when it arrived (or the
        wake-up), monotonic ns; ``late_ns``: how late that was; ``t_start``: when the
        process got to it (the tick's own compute time counts from there; default ``t_in``)."""
        ticks = self.stats.ticks
        sending = False
        for lane in self.lanes:
            frames = lane.out
            frames.clear()
            for axis in lane.axes:
                if axis.awaiting_answer:
                    frames += axis.answer()
                    axis.answered_in = ticks
                elif axis.profile.polls:  # a drive that sends only when asked is asked
                    frames += axis.profile.poll()
                axis.out_end = len(frames)
            sending = sending or bool(frames)
        ns = self.clock.ns
        encoded = ns()
        try:
            for lane in self.lanes:
                port = lane.port
                out = lane.out
                if lane.polled:  # replies to each frame: told apart by their time, each its own frame's
                    k = 0
                    for axis in lane.axes:
                        t = 0.0
                        while k < axis.out_end:
                            arb, data = out[k]
                            t = port.send(arb, data)
                            k += 1
                        if axis.profile.polls:
                            axis.profile.stamp(t)
                else:
                    for arb, data in out:
                        port.send(arb, data)
                if lane.cycle and not self.cycle_first:
                    self._send_cycle(lane)
        finally:  # a command may have gone out before a send failed: its record is kept
            for axis in self.axes:
                if axis.command_unrecorded:
                    axis.keep()
        sent = ns()
        if self.cycle_first and sending:
            self._window(sent - self.cycle_at)
        st = self.stats
        compute = encoded - (t_in if t_start is None else t_start)
        st.compute_ns.add(compute)
        st.latency_ns.add(sent - t_in)
        stalled = late_ns > STALL_NS
        st.stalls += stalled
        if sent - t_in > self.dt_ns:
            st.overruns += 1
            st.overruns_in_stalls += stalled
        st.ticks += 1
        if self.ring is not None:
            self.ring.add(self, t_in, compute, sent - t_in, late_ns)
        if self.progress is not None and st.ticks % self.progress_every == 0:
            self.progress(self)
        if self.telemetry is not None and st.ticks % self.telemetry_every == 0:
            axis = self.axes[0]
            ctrl = axis.ctrl
            obs = ctrl.observer
            tel = Telemetry(
                obs.x2hat,
                ctrl.tracking_error,
                obs.theta1_hat,
                obs.theta2_hat,
                ctrl.excitation.level,
                axis.sample or 0,
            )
            port = self.lanes[axis.lane].port
            for arb, data in self.telemetry.encode(tel):
                port.send(arb, data)
