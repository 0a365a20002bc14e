"""A logged run rebuilt from its CAN traffic, as the controller saw it.

Any log python-can reads (``can.LogReader``: blf, asc, candump log, csv, trc, mf4 with
asammdf) is decoded with the DBC and fed, frame by frame in logged order, through the same
pieces the loop used: :class:`drive.protocol.profile.BuiltinProfile` refuses what the loop
refused (CRC, counter, sample order) and places each position at its drive sample, and
:class:`drive.core.timeline.AppliedTorques` turns the commands sent and the drive's reports
into the torque held over every sample.  The run starts where the drive first reports
Enabled (with the newest position before it, as the loop does) and ends at the safe stop
(a zero-torque command followed by Disable).  The observer's inputs are then exactly the
loop's, real time or lockstep, losses and stalls included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from drive.core.timeline import AppliedTorques
from drive.errors import ConfigError, FrameError
from drive.files import check_regular
from drive.protocol.codec import Codec
from drive.protocol.profile import BuiltinProfile, DriveState, Position, State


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
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)  # by field, with "tick"
    truth_index: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames: int = 0
    invalid_frames: int = 0  # refused feedback frames (CRC, counter, sample order)
    repeated_frames: int = 0
    feedback_gaps: int = 0  # drive samples with no position
    command_gaps: int = 0  # commands missing, from counter gaps
    unanswered: int = 0  # positions observed but never answered (queued behind a newer one)
    inferred: int = 0  # samples whose torque was inferred (the drive's report was lost)
    foreign_frames: int = 0  # frames on the telemetry or truth ids that are not those

    @property
    def samples(self) -> int:
        """Positions observed (the length of each series)."""
        return int(self.index.size)


class _Reader:
    def __init__(self, codec: Codec, encoder_bits: int, hold: int) -> None:
        self.codec = codec
        self.profile = BuiltinProfile(codec, encoder_bits, hold)
        self.timeline = AppliedTorques(hold)
        self.index: list[int] = []
        self.counts: list[int] = []
        self.position: list[float] = []
        self.since: list[int] = []
        self.torque_sum: list[float] = []
        self.fb_time: list[float] = []
        self.tel: dict[str, list[float]] = {
            k: [] for k in ("tick", "speed", "error", "theta1", "theta2", "level")
        }
        self.pending_tel: dict[str, float] = {}
        self.truth_i: list[int] = []
        self.truth_v: list[float] = []
        self.commands: dict[int, tuple[float, float]] = {}  # answered sample -> (torque, time)
        self.running = False
        self.ended = False
        self.first: tuple[Position, int, float] | None = None  # newest position before Enabled
        self.held_command: tuple[int, float, float] | None = None  # the last command, not yet recorded
        self.last_counter: int | None = None
        empty = np.zeros(0)
        self.run = LoggedRun(empty, empty, empty, empty, empty, empty, empty, empty)

    def _observe(self, event: Position, counts: int, t: float) -> None:
        assert event.sample is not None and event.applied_age is not None
        sample = event.sample
        if self.index:
            last = self.index[-1]
            # a command missing from the log leaves its samples to inference, counted
            self.timeline.report(sample - 1, event.applied_age, strict=False)
            self.since.append(sample - last)
            self.torque_sum.append(self.timeline.torque_sum(last, sample))
            self.run.feedback_gaps += sample - last - 1
        else:
            self.since.append(0)
            self.torque_sum.append(0.0)
        self.index.append(sample)
        self.counts.append(counts)
        self.position.append(event.value)
        self.fb_time.append(t)

    def _flush_command(self) -> None:
        if self.held_command is not None:
            sample, torque, t = self.held_command
            self.timeline.command(sample, torque)
            self.commands[sample] = (torque, t)
            self.held_command = None

    def take(self, msg: can.Message) -> None:
        codec = self.codec
        arb = msg.arbitration_id
        data = bytes(msg.data)
        t = float(msg.timestamp)
        stopping = arb == codec.control_id and self.held_command is not None and self.running
        if stopping and codec.decode_control(data).command == "Disable":  # the safe stop: the run ends
            self.ended = True
            return
        self._flush_command()
        if arb == codec.command_id:
            cmd = codec.decode_command(data)
            if self.last_counter is not None:
                self.run.command_gaps += max(0, ((cmd.counter - self.last_counter) & 0xF) - 1)
            self.last_counter = cmd.counter
            if self.running:
                self.held_command = (self.profile.clock.near(cmd.sample), cmd.torque, t)
            return
        if arb in codec.telemetry_ids or arb == codec.truth_id:
            try:
                self._unprotected(arb, data)
            except FrameError:  # another protocol's frame on the same id (CiA 402 RPDO1 of node 1)
                self.run.foreign_frames += 1
            return
        if arb not in (codec.feedback_id, codec.status_id):
            return
        try:
            event = self.profile.handle(msg)
        except FrameError as exc:
            if arb == codec.feedback_id:
                if exc.repeated:
                    self.run.repeated_frames += 1
                else:
                    self.run.invalid_frames += 1
            return
        if isinstance(event, State):
            if not self.running and event.state == DriveState.ENABLED:
                self.running = True
                if self.first is not None:
                    self._observe(*self.first)
            return
        if isinstance(event, Position):
            counts = codec.decode_feedback(data).counts
            if self.running:
                self._observe(event, counts, t)
            else:
                self.first = (event, counts, t)

    def _unprotected(self, arb: int, data: bytes) -> None:
        codec = self.codec
        if arb == codec.truth_id:
            v = codec.decode_values(arb, data) or {}
            self.truth_i.append(self.profile.clock.sample or 0)
            self.truth_v.append(float(v[codec.roles.truth_speed]))
        else:
            self._telemetry(arb, data)

    def _telemetry(self, arb: int, data: bytes) -> None:
        t = self.codec.decode_telemetry(arb, data, self.pending_tel)
        if t is not None:
            for key, value in zip(
                ("speed", "error", "theta1", "theta2", "level", "tick"),
                (t.speed, t.tracking_error, t.theta1, t.theta2, t.excitation, t.tick),
                strict=True,
            ):
                self.tel[key].append(float(value))

    def result(self) -> LoggedRun:
        run = self.run
        run.index = np.asarray(self.index)
        run.counts = np.asarray(self.counts)
        run.position = np.asarray(self.position)
        run.samples_since = np.asarray(self.since)
        run.torque_sum = np.asarray(self.torque_sum)
        answered = [self.commands.get(i, (math.nan, math.nan)) for i in self.index]
        run.torque = np.asarray([a[0] for a in answered])
        run.command_time = np.asarray([a[1] for a in answered])
        run.unanswered = int(np.isnan(run.torque).sum())
        run.feedback_time = np.asarray(self.fb_time)
        run.telemetry = {key: np.asarray(values) for key, values in self.tel.items()}
        run.truth_index = np.asarray(self.truth_i)
        run.truth_speed = np.asarray(self.truth_v)
        run.inferred = self.timeline.inferred
        return run


def read_log(path: str | Path, codec: Codec, encoder_bits: int = 16, hold: int = 2) -> LoggedRun:
    """Decode ``path`` into a :class:`LoggedRun`; ``encoder_bits`` and ``hold`` as the run's
    settings had them (the position scale, the drive's command freshness)."""
    p = check_regular(path, "a traffic log")  # a FIFO would hang the reader
    if p.stat().st_size == 0:
        raise ConfigError(f"{p}: empty file, no frames")
    try:
        reader = can.LogReader(str(p))
    except ValueError as exc:
        raise ConfigError(f"{p}: not a log format python-can reads: {exc}") from None
    except Exception as exc:  # each reader fails its own way on a file that is not its format
        raise ConfigError(f"{p}: not a readable {p.suffix} log: {type(exc).__name__}: {exc}") from None
    r = _Reader(codec, encoder_bits, hold)
    try:
        for msg in reader:
            r.run.frames += 1
            if not r.ended:
                r.take(msg)
    except Exception as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{p}: cannot read the log after {r.run.frames} frames: {exc}") from None
    if not r.index:
        raise ConfigError(
            f"{p}: no valid {codec.roles.feedback} frames (id 0x{codec.feedback_id:03X}) in a run, in "
            f"{r.run.frames} frames; drive tune reads runs of the built-in drive (dbc/drive.dbc), "
            "not yet ODrive or CiA 402 logs"
        )
    return r.result()
