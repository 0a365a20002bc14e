"""``drive monitor``: a live view of a running loop from any python-can bus.

It only listens (nothing here calls ``send``): the drive's state and positions through
the profile's own decoding, the commands the controller sends, the built-in telemetry's
estimates and tracking error where the bus carries them, the frames lost, and the bus
load.  On a terminal the screen is redrawn in place with plain ANSI sequences (so it works
over SSH, with no curses), with small plots of the last values; into a pipe it prints one
line per refresh.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Iterable
from typing import TextIO

import can

from drive.errors import AnotherSender, FrameError
from drive.protocol.busload import nominal_bits
from drive.protocol.codec import Codec
from drive.protocol.profile import DriveProfile, Position, State
from drive.protocol.states import DriveState

BARS = "▁▂▃▄▅▆▇█"
CLEAR = "\x1b[H\x1b[2J"  # cursor home, clear the screen


def sparkline(values: Iterable[float], width: int) -> str:
    """The last ``width`` values as a row of block characters, scaled to their own range."""
    vals = [v for v in list(values)[-width:] if math.isfinite(v)]
    if not vals:
        return ""
    low, high = min(vals), max(vals)
    span = high - low or 1.0
    return "".join(BARS[min(len(BARS) - 1, int((v - low) / span * len(BARS)))] for v in vals)


class View:
    """What the monitor shows, fed frame by frame (pure: the time comes with each frame)."""

    def __init__(self, profile: DriveProfile, codec: Codec, bitrate: float, width: int = 60) -> None:
        self.profile = profile
        profile.listening()
        self.codec = codec
        self.bitrate = bitrate
        self.data_ratio = 1.0  # the nominal over the data bit rate (CAN FD)
        self.width = width
        self.frames = 0
        self.refused = 0  # frames of the protocol that failed their checks
        self.state: DriveState | None = None  # none heard yet
        self.fault = ""
        self.position: float | None = None
        self.commanded: float | None = None
        self.applied: float | None = None
        self.estimates: dict[str, float] = {}
        self.lost = 0  # drive samples with no position, where the protocol counts them
        self.last: float | None = None  # timestamp of the last frame heard
        self._sample: int | None = None
        self._bits: deque[tuple[float, int]] = deque()  # (time, bits) of the last second
        self._tel = codec.telemetry.assembler()
        self.errors: deque[float] = deque(maxlen=width)
        self.torques: deque[float] = deque(maxlen=width)
        self.positions: deque[float] = deque(maxlen=width)

    def feed(self, msg: can.Message) -> None:
        self.frames += 1
        t = self.last = msg.timestamp
        self._bits.append(
            (
                t,
                nominal_bits(
                    len(msg.data), msg.is_extended_id, msg.is_fd, msg.bitrate_switch, self.data_ratio
                ),
            )
        )
        while self._bits and self._bits[0][0] < t - 1.0:
            self._bits.popleft()
        if msg.is_error_frame or (msg.is_extended_id and not self.profile.extended):  # someone else's
            return
        try:
            self.profile.sent(msg)
            commanded = self.profile.commanded(msg)
            if commanded is not None:
                self.commanded = commanded
                self.torques.append(commanded)
                return
            if msg.arbitration_id in self.codec.telemetry.ids:
                self._telemetry(msg)
                return
            event = self.profile.listen(msg)
        except (FrameError, AnotherSender):  # corrupt, repeated, forged or replayed: shown, not used
            self.refused += 1
            return
        if isinstance(event, Position):
            self._position(event)
            event = event.state
        if isinstance(event, State):
            self.state, self.fault = event.state, event.fault
            if event.applied_torque is not None:
                self.applied = event.applied_torque

    def _position(self, event: Position) -> None:
        self.position = event.value
        self.positions.append(event.value)
        if event.sample is not None:
            if self._sample is not None and event.sample > self._sample + 1:
                self.lost += event.sample - self._sample - 1
            self._sample = event.sample

    def _telemetry(self, msg: can.Message) -> None:
        """The built-in telemetry: three frames a tick (state, estimates, level)."""
        t = self._tel.feed(msg.arbitration_id, msg.data)
        if t is not None:
            self.estimates = {
                "x2hat": t.speed,
                "error": t.tracking_error,
                "theta1_hat": t.theta1,
                "theta2_hat": t.theta2,
                "excitation": t.excitation,
            }
            self.errors.append(abs(t.tracking_error))

    @property
    def bus_load(self) -> float:
        """Share of the bus's bit rate the frames of the last second took (no stuffing)."""
        return sum(b for _, b in self._bits) / self.bitrate

    def quiet(self, now: float) -> str:
        """How long the bus has been silent, said where it is more than a second: what is
        shown is then that old."""
        if self.last is None:
            return "no frame heard yet"
        silent = now - self.last
        return f"no frame for {silent:.1f} s" if silent > 1.0 else ""

    def lines(self, now: float | None = None) -> list[str]:
        def num(x: float | None, unit: str = "") -> str:
            return "n/a" if x is None else f"{x:.4g}{unit}"

        e = self.estimates
        state = "unknown" if self.state is None else str(self.state)
        if self.state is DriveState.FAULT:
            state += f" ({self.fault})"
        out = [
            f"drive monitor: {self.profile.name} drive, listening (sends nothing)",
            f"state       {state}",
            f"position    {num(self.position, ' rad')}   {sparkline(self.positions, self.width)}",
            f"torque      commanded {num(self.commanded, ' N m')}, applied {num(self.applied, ' N m')}"
            f"   {sparkline(self.torques, self.width)}",
        ]
        said = self.profile.reported()
        if said:
            words = {"speed": " rad/s", "torque": " N m", "voltage": " V"}
            words.update(temperature=" deg C", rotor_temperature=" deg C")
            told = ", ".join(f"{k} {num(v, words.get(k, ''))}" for k, v in said.items())
            out.append(f"drive says  {told} (its own: the law uses neither)")
        if e:
            out += [
                f"estimates   x2hat {e['x2hat']:.4g} rad/s, theta1_hat {e['theta1_hat']:.4g}, "
                f"theta2_hat {e['theta2_hat']:.4g}, excitation {e['excitation']:.3g}",
                f"|r - y|     {abs(e['error']):.3g} rad   {sparkline(self.errors, self.width)}",
            ]
        else:
            out.append("estimates   n/a: no built-in telemetry on this bus (telemetry_every)")
        lost = f"{self.lost} samples lost" if self._sample is not None else "samples lost: n/a"
        load = f"load {100 * self.bus_load:.1f} %"
        out.append(f"bus         {self.frames} frames, {self.refused} refused, {lost}, {load}")
        quiet = "" if now is None else self.quiet(now)
        if quiet:
            out.append(f"            {quiet}: what is shown is that old")
        return out

    def line(self, now: float | None = None) -> str:
        """One line, for a pipe."""
        quiet = "" if now is None else self.quiet(now)
        e = self.estimates
        est = f" theta1_hat={e['theta1_hat']:.4g} theta2_hat={e['theta2_hat']:.4g}" if e else ""
        return (
            f"state={self.state or 'unknown'} position={self.position} commanded={self.commanded} "
            f"applied={self.applied}{est} frames={self.frames} refused={self.refused} "
            f"lost={self.lost} load={100 * self.bus_load:.1f}%" + (f" ({quiet})" if quiet else "")
        )


def play_log(frames: Iterable[can.Message], view: View, every_s: float, out: TextIO = sys.stdout) -> int:
    """Feed ``view`` a whole log: a line each ``every_s`` of the log's own time, then the
    view at its end; the frames it held."""
    shown: float | None = None
    count = 0
    for msg in frames:
        view.feed(msg)
        count += 1
        if shown is None:
            shown = msg.timestamp
        elif msg.timestamp - shown >= every_s:
            shown = msg.timestamp
            out.write(f"{msg.timestamp:.3f} {view.line()}\n")
    out.write("\n".join(view.lines()) + "\n")
    out.flush()
    return count


def run_monitor(
    bus: can.BusABC, view: View, seconds: float | None, every_s: float = 0.25, out: TextIO = sys.stdout
) -> None:
    """Feed ``view`` from ``bus`` and show it every ``every_s`` until ``seconds`` pass."""
    tty = out.isatty()
    end = None if seconds is None else time.monotonic() + seconds
    shown = time.monotonic()
    while end is None or time.monotonic() < end:
        msg = bus.recv(every_s / 4)
        if msg is not None:
            view.feed(msg)
        now = time.monotonic()
        if now - shown >= every_s:
            shown = now
            wall = time.time()  # the clock receive timestamps are on
            if tty:
                out.write(CLEAR + "\n".join(view.lines(wall)) + "\n")
            else:
                out.write(view.line(wall) + "\n")
            out.flush()
