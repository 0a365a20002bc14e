"""A logged run rebuilt from its CAN traffic: samples, commands, telemetry, truth.

Any log python-can reads (``can.LogReader``: blf, asc, candump log, csv, trc, mf4 with
asammdf) is decoded with the DBC.  Each valid encoder feedback is a sample; the first
torque command after it is the torque held over that sample.  The feedback counter tells
the true sample index, so frames missing from the log are counted and the replay spans
the gap instead of shifting every later sample.  A command logged while no sample waits
for one (the zero torque of a safe stop, sent before the drive's last feedback was read)
holds over the next sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from drive.errors import ConfigError, FrameError
from drive.protocol.codec import Codec


@dataclass
class LoggedRun:
    """Series of one run, indexed by sample (tick) number."""

    index: np.ndarray  # true sample number of each feedback kept
    counts: np.ndarray  # encoder counts at each sample
    torque: np.ndarray  # command held after each sample (NaN where none was logged)
    feedback_time: np.ndarray  # log timestamps of the feedback frames
    command_time: np.ndarray  # log timestamp of the command answering each sample
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)  # by field, with "tick"
    truth_index: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames: int = 0
    invalid_frames: int = 0
    feedback_gaps: int = 0  # feedback frames missing, from counter gaps
    command_gaps: int = 0  # commands missing, from counter gaps
    unanswered: int = 0  # samples with no command logged after them

    @property
    def samples(self) -> int:
        return int(self.counts.size)


def read_log(path: str | Path, codec: Codec) -> LoggedRun:
    """Decode ``path`` into a :class:`LoggedRun`."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: log file not found")
    try:
        reader = can.LogReader(str(p))
    except ValueError as exc:
        raise ConfigError(f"{p}: not a log format python-can reads: {exc}") from None
    index: list[int] = []
    counts: list[int] = []
    torque: list[float] = []
    fb_time: list[float] = []
    cmd_time: list[float] = []
    tel: dict[str, list[float]] = {k: [] for k in ("tick", "speed", "error", "theta1", "theta2", "level")}
    pending: dict[str, float] = {}
    truth_i: list[int] = []
    truth_v: list[float] = []
    empty = np.zeros(0)
    run = LoggedRun(empty, empty, empty, empty, empty)
    last_fb: int | None = None
    last_cmd: int | None = None
    k = -1
    answered = True
    early: tuple[float, float] | None = None
    r = codec.roles
    tel_state, tel_est, tel_exc = codec.telemetry_ids
    try:
        for msg in reader:
            run.frames += 1
            arb = msg.arbitration_id
            data = bytes(msg.data)
            try:
                if arb == codec.feedback_id:
                    fb = codec.decode_feedback(data)
                    delta = 1 if last_fb is None else (fb.counter - last_fb) & 0xF
                    if delta == 0:
                        run.invalid_frames += 1  # a repeated frame: not a new sample
                        continue
                    run.feedback_gaps += delta - 1
                    last_fb = fb.counter
                    k += delta
                    if not answered:
                        run.unanswered += 1
                    index.append(k)
                    counts.append(fb.counts)
                    fb_time.append(float(msg.timestamp))
                    if early is not None:  # a command logged before this feedback was
                        torque.append(early[0])
                        cmd_time.append(early[1])
                        early, answered = None, True
                    else:
                        torque.append(float("nan"))
                        cmd_time.append(float("nan"))
                        answered = False
                elif arb == codec.command_id:
                    cmd = codec.decode_command(data)
                    if last_cmd is not None:
                        run.command_gaps += max(0, ((cmd.counter - last_cmd) & 0xF) - 1)
                    last_cmd = cmd.counter
                    if not answered:
                        torque[-1] = cmd.torque
                        cmd_time[-1] = float(msg.timestamp)
                        answered = True
                    else:  # sent before the next feedback reached the log: it holds over that one
                        early = (cmd.torque, float(msg.timestamp))
                elif arb in (tel_state, tel_est, tel_exc):
                    v = codec.decode_values(arb, data) or {}
                    if arb == tel_state:
                        pending = {"speed": v[r.telemetry_speed], "error": v[r.telemetry_error]}
                    elif arb == tel_est:
                        pending.update(theta1=v[r.telemetry_theta1], theta2=v[r.telemetry_theta2])
                    elif len(pending) == 4:
                        pending.update(level=v[r.telemetry_level], tick=v[r.telemetry_tick])
                        for key, value in pending.items():
                            tel[key].append(float(value))
                        pending = {}
                elif arb == codec.truth_id:
                    v = codec.decode_values(arb, data) or {}
                    truth_i.append(k)
                    truth_v.append(float(v[r.truth_speed]))
            except FrameError:
                run.invalid_frames += 1
    except Exception as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{p}: cannot read the log after {run.frames} frames: {exc}") from None
    if not counts:
        raise ConfigError(
            f"{p}: no valid {codec.roles.feedback} frames "
            f"(id 0x{codec.feedback_id:03X}) in {run.frames} frames"
        )
    run.index = np.asarray(index)
    run.counts = np.asarray(counts)
    run.torque = np.asarray(torque)
    run.feedback_time = np.asarray(fb_time)
    run.command_time = np.asarray(cmd_time)
    run.telemetry = {key: np.asarray(values) for key, values in tel.items()}
    run.truth_index = np.asarray(truth_i)
    run.truth_speed = np.asarray(truth_v)
    return run
