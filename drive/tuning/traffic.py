"""A logged run rebuilt from its CAN traffic, as the controller saw it.

Any log python-can reads (``can.LogReader``: blf, mcap, asc, candump log, csv, trc, mf4
with asammdf) is decoded with the DBC and fed, frame by frame in logged order, through the same
pieces the loop used: :class:`drive.protocol.profiles.builtin.BuiltinProfile` refuses what the loop
refused (CRC, counter, sample order) and places each position at its drive sample, and
:class:`drive.core.timeline.AppliedTorques` turns the commands sent and the drive's reports
into the torque held over every sample.  The run starts where the drive first reports
Enabled (with the newest position before it, as the loop does) and ends at the safe stop
(a zero-torque command followed by Disable).  The observer's inputs are then exactly the
loop's, real time or lockstep, losses and stalls included.
"""

from __future__ import annotations

import gc
import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from drive.core.timeline import AppliedTorques
from drive.errors import AnotherSender, ConfigError, FrameError
from drive.files import check_regular
from drive.protocol.codec import Codec
from drive.protocol.profile import DriveProfile, Event, Position, State, frame_key
from drive.protocol.profiles.builtin import BuiltinProfile
from drive.protocol.profiles.cia402 import CiA402Profile
from drive.protocol.states import ControlCommand, DriveState
from drive.runtime import mcap_log
from drive.runtime.sequencer import CADENCE_SEEN
from drive.settings.controller import DriveSettings, load_settings
from drive.tuning import logpipe


@dataclass
class LoggedRun:
    """Series of one run, one entry per position the controller observed."""

    index: np.ndarray  # drive sample of each position
    counts: np.ndarray  # the position signal (encoder counts)
    position: np.ndarray  # rad, as the controller computed it
    samples_since: np.ndarray  # drive samples since the previous position (0 for the first)
    torque_sum: np.ndarray  # sum of the torques held over those samples, N m
    torque: np.ndarray  # command answering each position (NaN where none was sent)
    feedback_time: np.ndarray  # log timestamps of the feedback frames
    command_time: np.ndarray  # log timestamp of the command answering each position
    applied_age: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # reported, or -1
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)  # by field, with "tick"
    truth_index: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # the drive's own speed with its positions (MIT mode, moteus): shown, never replayed
    drive_index: np.ndarray = field(default_factory=lambda: np.zeros(0))
    drive_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames: int = 0
    invalid_frames: int = 0  # refused feedback frames (CRC, counter, sample order)
    repeated_frames: int = 0
    feedback_gaps: int = 0  # drive samples with no position
    command_gaps: int = 0  # commands missing, from counter gaps
    unanswered: int = 0  # positions observed but never answered (queued behind a newer one)
    inferred: int = 0  # samples whose torque was inferred (the drive's report was lost)
    foreign_frames: int = 0  # frames on the telemetry or truth ids that are not those, or received on ours
    extended_frames: int = 0  # 29-bit frames: someone else's, not read
    untrusted: dict[str, int] = field(default_factory=dict)  # frames refused, by kind (UNTRUSTED)
    first_untrusted: str = ""  # the first frame refused: its kind and what was wrong with it
    untrusted_sample: int | None = None  # the drive sample the run had reached then

    @property
    def samples(self) -> int:
        """Positions observed (the length of each series)."""
        return int(self.index.size)

    def refused_line(self) -> str:
        """What the log holds that the checks refused, and where the first came; "" if nothing."""
        if not self.untrusted:
            return ""
        kinds = ", ".join(f"{n} {kind}" for kind, n in self.untrusted.items())
        at = "" if self.untrusted_sample is None else f" at drive sample {self.untrusted_sample}"
        return f"frames refused, never used: {kinds}; the first{at}: {self.first_untrusted}"


# what a frame refused in a log was, as the loop's checks tell it
FORGED = "forged or replayed"  # a counter stream interleaved with the genuine one
REPEATED = "repeated"  # the last frame again
CORRUPT = "corrupt"  # CRC, length, a counter or sample out of order
FOREIGN = "foreign sender"  # received on an id the controller sends
UNTRUSTED = (FORGED, REPEATED, CORRUPT, FOREIGN)


class _Series:
    """The series of one axis, as the loop observed its positions."""

    own: set[int]  # the ids the controller sends, as its subclass knows them

    def __init__(self, hold: int | None) -> None:
        self.timeline = AppliedTorques(hold)
        self.index: list[int] = []
        self.counts: list[int] = []
        self.position: list[float] = []
        self.since: list[int] = []
        self.torque_sum: list[float] = []
        self.fb_time: list[float] = []
        self.ages: list[int] = []  # the applied age each position reported (-1: none)
        self.commands: dict[int, tuple[float, float]] = {}  # answered sample -> (torque, time)
        empty = np.zeros(0)
        self.run = LoggedRun(empty, empty, empty, empty, empty, empty, empty, empty)

    def said_speed(self, said: list[tuple[int, float]]) -> None:
        """The drive's own speed with its positions, by sample."""
        if said:
            self.run.drive_index = np.asarray([i for i, _ in said])
            self.run.drive_speed = np.asarray([v for _, v in said])

    def refuse(self, kind: str, what: str) -> None:
        """A frame that failed the loop's checks: counted by kind, never used; the first
        is kept with the drive sample the run had reached, where the report marks it."""
        run = self.run
        run.untrusted[kind] = run.untrusted.get(kind, 0) + 1
        if kind == REPEATED:
            run.repeated_frames += 1
        elif kind != FOREIGN:
            run.invalid_frames += 1
        else:
            run.foreign_frames += 1
        if not run.first_untrusted:
            run.first_untrusted = f"{kind}: {what}"
            run.untrusted_sample = self.index[-1] if self.index else None

    def foreign(self, arb: int, rx: bool, directional: bool) -> bool:
        """Whether a frame on ``arb`` was received (``rx``, where the log keeps directions:
        ``directional``) on an id the controller sends, ``own``: another sender's, counted."""
        if not (directional and rx and arb in self.own):
            return False
        name = self.message_name(arb)
        self.refuse(FOREIGN, f"{name or 'a frame'} (0x{arb:03X}) received; the controller sends it")
        return True

    def message_name(self, arb: int) -> str | None:
        """The name of the frame on ``arb``, where the profile knows it."""
        raise NotImplementedError

    def _observe(self, event: Position, counts: int, t: float) -> None:
        """As :meth:`drive.runtime.axis.Axis.observe`: the torque held since the last."""
        sample = event.sample if event.sample is not None else (self.index[-1] + 1 if self.index else 0)
        if self.index:
            last = self.index[-1]
            if event.applied_age is not None:  # a command missing from the log: its samples inferred
                self.timeline.report(sample - 1, event.applied_age, strict=False)
            self.since.append(sample - last)
            self.torque_sum.append(self.timeline.torque_sum(last, sample))
        else:
            self.since.append(0)
            self.torque_sum.append(0.0)
        self.index.append(sample)
        self.counts.append(counts)
        self.position.append(event.value)
        self.fb_time.append(t)
        self.ages.append(-1 if event.applied_age is None else event.applied_age)

    def result(self) -> LoggedRun:
        run = self.run
        run.index = np.asarray(self.index)
        run.counts = np.asarray(self.counts)
        run.position = np.asarray(self.position)
        run.samples_since = np.asarray(self.since)
        run.feedback_gaps = (
            int(run.samples_since[1:].sum()) - (run.samples_since.size - 1) if self.since else 0
        )
        run.torque_sum = np.asarray(self.torque_sum)
        answered = [self.commands.get(i, (math.nan, math.nan)) for i in self.index]
        run.torque = np.asarray([a[0] for a in answered])
        run.command_time = np.asarray([a[1] for a in answered])
        run.unanswered = int(np.isnan(run.torque).sum())
        run.feedback_time = np.asarray(self.fb_time)
        run.applied_age = np.asarray(self.ages, dtype=int)
        run.inferred = self.timeline.inferred
        return run


class _Reader(_Series):
    def __init__(self, codec: Codec, encoder_bits: int, hold: int, directional: bool) -> None:
        super().__init__(hold)
        self.codec = codec
        self.directional = directional  # the format keeps which frames were sent: ours
        self.own = {codec.command.frame_id, codec.control.frame_id, *codec.telemetry.ids}
        self.profile = BuiltinProfile(codec, encoder_bits, hold)
        self.tel: dict[str, list[float]] = {
            k: [] for k in ("tick", "speed", "error", "theta1", "theta2", "level")
        }
        self.pending_tel = codec.telemetry.assembler()
        self.truth_i: list[int] = []
        self.truth_v: list[float] = []
        self.running = False
        self.ended = False
        self.first: tuple[Position, int, float] | None = None  # newest position before Enabled
        self.held_command: tuple[int, float, float] | None = None  # the last command, not yet recorded
        self.last_counter: int | None = None
        self.feedback_id, self.status_id = codec.feedback.frame_id, codec.status.frame_id
        self.command_id, self.control_id = codec.command.frame_id, codec.control.frame_id
        self.unprotected = {*codec.telemetry.ids, codec.truth.frame_id}
        self.in_counts = codec.roles.position_unit == "counts"

    def message_name(self, arb: int) -> str | None:
        return self.codec.message_name(arb)

    def _flush_command(self) -> None:
        if self.held_command is not None:
            sample, torque, t = self.held_command
            self.timeline.command(sample, torque)
            self.commands[sample] = (torque, t)
            self.held_command = None

    def take(self, arb: int, rx: bool, t: float, data: bytes) -> None:
        """One frame of the log: its id, whether it was received, its timestamp and data."""
        if self.foreign(arb, rx, self.directional):
            return
        try:
            self._take(arb, t, data)
        except AnotherSender as exc:
            self.refuse(FORGED, str(exc))
        except FrameError as exc:
            self.refuse(REPEATED if exc.repeated else CORRUPT, str(exc))

    def _take(self, arb: int, t: float, data: bytes) -> None:
        # every frame of a log passes here: the common ones first, each decoded once
        if self.held_command is not None:
            if (
                arb == self.control_id
                and self.running
                and self.codec.control.decode(data).command is ControlCommand.DISABLE
            ):  # the safe stop: the run ends
                self.ended = True
                return
            self._flush_command()
        if arb == self.feedback_id or arb == self.status_id:
            self._drive(arb, t, data)
        elif arb == self.command_id:
            torque, counter, sample = self.codec.command.fields(data)  # TorqueCommand's
            if self.last_counter is not None:
                self.run.command_gaps += max(0, ((counter - self.last_counter) & 0xF) - 1)
            self.last_counter = counter
            if self.running:
                self.held_command = (self.profile.clock.near(sample), torque, t)
        elif arb in self.unprotected:
            try:
                self._unprotected(arb, data)
            except FrameError:  # another protocol's frame on the same id (CiA 402 RPDO1 of node 1)
                self.run.foreign_frames += 1

    def _drive(self, arb: int, t: float, data: bytes) -> None:
        """A feedback or status frame, through the loop's own checks (what they refuse,
        :meth:`take` counts)."""
        event = self.profile.handle_data(arb, data)
        if isinstance(event, Position):
            # the position signal: in counts, from the position in rad (counts times the
            # quantum, exactly undone), else decoded again
            if self.in_counts:
                counts = round(event.value / self.profile.q)
            else:
                counts = int(self.codec.feedback.decode(data).position)
            if self.running:
                self._observe(event, counts, t)
            else:
                self.first = (event, counts, t)
        elif isinstance(event, State) and not self.running and event.state == DriveState.ENABLED:
            self.running = True
            if self.first is not None:
                self._observe(*self.first)

    def _unprotected(self, arb: int, data: bytes) -> None:
        codec = self.codec
        if arb == codec.truth.frame_id:
            speed = codec.truth.decode(data).speed
            self.truth_i.append(self.profile.clock.sample or 0)
            self.truth_v.append(float(speed))
        else:
            self._telemetry(arb, data)

    def _telemetry(self, arb: int, data: bytes) -> None:
        t = self.pending_tel.feed(arb, data)
        if t is not None:
            for key, value in zip(
                ("speed", "error", "theta1", "theta2", "level", "tick"),
                (t.speed, t.tracking_error, t.theta1, t.theta2, t.excitation, t.tick),
                strict=True,
            ):
                self.tel[key].append(float(value))

    def result(self) -> LoggedRun:
        run = super().result()
        run.telemetry = {key: np.asarray(values) for key, values in self.tel.items()}
        run.truth_index = np.asarray(self.truth_i)
        run.truth_speed = np.asarray(self.truth_v)
        return run


class _AxisSeries(_Series):
    """One axis of a drive profile other than the built-in, as a listener follows it."""

    def __init__(self, name: str, profile: DriveProfile, q: float) -> None:
        super().__init__(profile.hold)
        self.name = name
        self.profile = profile
        self.q = q  # rad per count, for the counts series
        self.state: DriveState | None = None
        self.pending: tuple[Position, int, float] | None = None  # the newest position before the run
        self.arrivals = 0  # positions since every axis said Enabled
        # every frame on these is the controller's, sent (an id the drive replies on too: not)
        self.own = set(profile.send_ids()) - set(profile.receive_ids())
        self.sends = set(profile.send_ids()) - {arb for arb, _ in profile.cycle_frames()}
        self.said: list[tuple[int, float]] = []  # (sample, the drive's own speed)
        self.speed: float | None = None  # with the last position
        self.pending_speed: float | None = None  # with the pending one

    def message_name(self, arb: int) -> str | None:
        return self.profile.message_name(arb)

    def positioned(self, event: Position, t: float, running: bool) -> None:
        entry = (event, round(event.value / self.q), t)
        self.speed = self.profile.reported().get("speed")
        if running:
            self.observe(entry)
        else:
            self.pending = entry
            self.pending_speed = self.speed
            self.arrivals += 1

    def observe(self, entry: tuple[Position, int, float], pending: bool = False) -> None:
        """A position observed, and the drive's own speed with it where it says one."""
        self._observe(*entry)
        speed = self.pending_speed if pending else self.speed
        if speed is not None:
            self.said.append((self.index[-1], speed))


class _Listener:
    """The loop's view of a CiA 402 or ODrive run, rebuilt from its log: each frame goes
    through the axes' profiles as the loop's :meth:`ControlLoop.handle` takes it (the
    first axis it belongs to), the run starts as the sequencer starts it (every axis
    Enabled, then the positions timed where they carry no sample count) with each axis's
    newest position, and ends at the first frame of a safe stop."""

    def __init__(
        self, settings: DriveSettings, codec: Codec, rated: dict[str, float], directional: bool
    ) -> None:
        self.directional = directional  # the format keeps which frames were sent: ours
        q = settings.position_step
        self.axes: list[_AxisSeries] = []
        for spec in settings.axis_list():
            name = settings.axis_name(spec.node_id)
            profile = settings.make_profile(spec.node_id)
            if isinstance(profile, CiA402Profile):
                torque = rated.get(name, settings.rated_torque)
                if torque is None:
                    raise ConfigError(
                        f"{name}: the rated torque 0x6076 is not in the settings, nor in a run record "
                        "beside the log: set rated_torque"
                    )
                profile.set_rated(torque)
            profile.listening()
            profile.startup()  # the state machine as the loop's, waiting for Enabled
            self.axes.append(_AxisSeries(name, profile, q))
        self.extended = any(a.profile.extended for a in self.axes)  # 29-bit ids are the drive's
        # positions timed before the run, as the loop times them: not against a lockstep peer,
        # whose positions come only in answer to commands (the loop's wait for them ends at
        # once, on its drive clock)
        self.timed = settings.drive_time_is_wall_time and all(
            a.profile.placed_by_arrival and not a.profile.cycle_frames() for a in self.axes
        )
        self.running = False
        self.ended = False
        self.enabled = False  # every axis said Enabled, the positions being timed (ODrive)

    def foreign(self, msg: can.Message) -> bool:
        """Whether ``msg`` was received on an id the controller sends: another sender's,
        counted on the first axis whose id it is."""
        key, rx = frame_key(msg), bool(msg.is_rx)
        return any(axis.foreign(key, rx, self.directional) for axis in self.axes)

    def take(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or self.foreign(msg):
            return
        arb = frame_key(msg)
        t = float(msg.timestamp)
        for axis in self.axes:
            profile = axis.profile
            if arb in axis.sends:
                profile.sent(msg)  # a drive that answers each frame counts its time in them
            if self.running and profile.stops(msg):
                self.ended = True
                return
            torque = profile.commanded(msg)
            if torque is not None:
                if self.running and axis.index:  # the command answers the axis's newest position
                    axis.timeline.command(axis.index[-1], torque)
                    axis.commands[axis.index[-1]] = (torque, t)
                return
            if arb in axis.sends and arb in axis.own:  # the loop's request: the state it waits for is to come
                if not self.running:
                    axis.state = None
                return
            try:
                event = profile.listen(msg)
            except AnotherSender as exc:
                axis.refuse(FORGED, str(exc))
                return
            except FrameError as exc:
                axis.refuse(REPEATED if exc.repeated else CORRUPT, str(exc))
                return
            if event is None:
                continue
            self._event(axis, event, t)
            return

    def _event(self, axis: _AxisSeries, event: Event, t: float) -> None:
        state = event.state if isinstance(event, Position) else event
        if state is not None:
            axis.state = state.state
        if isinstance(event, Position):
            axis.positioned(event, t, self.running)
        if not self.running:
            self._start()

    def _start(self) -> None:
        """As :func:`drive.runtime.sequencer.enable`: every axis Enabled, then (positions on
        the drive's own clock) ``CADENCE_SEEN`` of them timed on each, then the run."""
        if not self.enabled:
            if not all(a.state == DriveState.ENABLED for a in self.axes):
                return
            self.enabled = True
            for a in self.axes:
                a.arrivals = 0
        if self.timed and any(a.pending is not None and a.arrivals < CADENCE_SEEN for a in self.axes):
            return
        self.running = True
        for a in self.axes:
            if a.pending is not None:
                a.observe(a.pending, pending=True)
                a.pending = None


LOG_SUFFIXES = (".blf", ".mcap", ".asc", ".log", ".csv", ".trc", ".mf4")
UNDIRECTED = (".csv", ".db")  # python-can's writers of these keep no direction: every frame reads as received


def find_log(run_dir: Path) -> Path:
    summary = run_dir / "summary.json"
    if summary.exists():
        logged = json.loads(summary.read_text()).get("log_file")
        if logged and Path(logged).exists():
            return Path(logged)
    for suffix in LOG_SUFFIXES:
        found = sorted(run_dir.glob(f"*{suffix}"))
        if found:
            return found[0]
    raise ConfigError(f"{run_dir}: no traffic log ({', '.join(LOG_SUFFIXES)}) in the run folder")


def _log_reader(p: Path) -> Iterable[can.Message]:
    if p.stat().st_size == 0:
        raise ConfigError(f"{p}: empty file, no frames")
    if p.suffix.lower() == mcap_log.SUFFIX:
        mcap_log.need_mcap(p)
        mcap_log.register()
    try:
        return can.LogReader(str(p))
    except ValueError as exc:
        raise ConfigError(f"{p}: not a log format python-can reads: {exc}") from None
    except Exception as exc:  # each reader fails its own way on a file that is not its format
        raise ConfigError(f"{p}: not a readable {p.suffix} log: {type(exc).__name__}: {exc}") from None


def open_log(path: str | Path) -> Iterable[can.Message]:
    """The frames of a traffic log file, in any format python-can reads; refused in one line
    where it is not a readable log (a FIFO, an empty file, another format)."""
    return _log_reader(check_regular(path, "a traffic log"))


def _read_records(r: _Reader, frames: Iterable[logpipe.Record], count: list[int]) -> None:
    """The built-in drive's log, a record a frame (see :mod:`drive.tuning.logpipe`)."""
    for t, arb, flags, data in frames:
        count[0] += 1
        if flags & logpipe.EXTENDED:  # ours are 11-bit: someone else's, whatever its low bits
            count[1] += 1
        elif not r.ended:
            r.take(arb, bool(flags & logpipe.RX), t, data)
        else:  # after the run's end, another sender's frames are still counted
            r.foreign(arb, bool(flags & logpipe.RX), r.directional)


def _read_messages(r: _Listener, frames: Iterable[can.Message], count: list[int]) -> None:
    """Another profile's log, as :func:`_read_records` reads the built-in's."""
    for msg in frames:
        count[0] += 1
        if msg.is_extended_id and not r.extended:
            count[1] += 1
        elif not r.ended:
            r.take(msg)
        else:
            r.foreign(msg)


def on_channel(reader: Iterable[can.Message], channel: int) -> Iterator[can.Message]:
    """The frames of one bus of a log of several (python-can's readers give its channel)."""
    for msg in reader:
        if msg.channel == channel:
            yield msg


def read_log(
    path: str | Path,
    settings: DriveSettings | None = None,
    axis: str | None = None,
    rated_torque: dict[str, float] | None = None,
    channel: int | None = None,
) -> LoggedRun:
    """Decode ``path`` into a :class:`LoggedRun` of ``axis`` (default: the first), read with
    the profile, encoder, rate, axes and DBC of ``settings`` (default: the defaults) as the
    run had them; ``rated_torque``: a
    CiA 402 drive's 0x6076 by axis, as read at the run's set-up (else the settings');
    ``channel``: of a run on several buses, the frames of this bus's channel alone."""
    s = settings if settings is not None else load_settings(None)
    codec = s.codec
    p = check_regular(path, "a traffic log")  # a FIFO would hang the reader
    reader: Iterable[can.Message] = _log_reader(p)
    if channel is not None:
        reader = on_channel(reader, channel)
    names = [s.axis_name(spec.node_id) for spec in s.axis_list()]
    if axis is not None and axis not in names:
        raise ConfigError(f"{p}: no axis {axis!r} in the settings; expected one of {', '.join(names)}")
    r: _Reader | _Listener = (
        _Reader(codec, s.encoder_bits, s.command_hold_samples, p.suffix.lower() not in UNDIRECTED)
        if s.profile == "builtin"
        else _Listener(s, codec, rated_torque or {}, p.suffix.lower() not in UNDIRECTED)
    )
    count = [0, 0]  # frames, of which extended
    collecting = gc.isenabled()
    # a log's frames and series make no reference cycles: the collector would only walk the
    # growing series again and again (about 3 % of a drive tune)
    gc.disable()
    records = logpipe.records(reader)  # not started (no child) until the built-in's reader asks
    try:
        if isinstance(r, _Reader):
            _read_records(r, records, count)
        else:
            _read_messages(r, reader, count)
    except Exception as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{p}: cannot read the log after {count[0]} frames: {exc}") from None
    finally:
        records.close()  # the child ended now, whatever stopped the reading (an error's traceback
        # would keep the generator, and a child waiting on a full pipe, alive)
        if collecting:
            gc.enable()
        stop = getattr(reader, "stop", None)  # a python-can reader closes its file so (read in a
        if callable(stop):  # child, this process's copy was never read to its end, which does)
            stop()
    frames, extended = count
    series: _Series = r if isinstance(r, _Reader) else r.axes[names.index(axis or names[0])]
    series.run.frames = frames
    series.run.extended_frames = extended
    if not series.index:
        said = f"{s.profile} drive" + (f" {axis or names[0]}" if len(names) > 1 else "")
        raise ConfigError(
            f"{p}: no position of the {said} in a run (its drive reporting Enabled), in {frames} "
            "frames: is it a log of that drive, read with the run's settings (profile, node ids)?"
        )
    if isinstance(series, _AxisSeries):
        series.said_speed(series.said)
    return series.result()
