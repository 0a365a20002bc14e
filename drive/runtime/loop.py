"""The controller node's loop: feedback in, one controller tick per axis, commands out.

Per tick: the latest valid position of every axis, then each axis's
:class:`AdaptiveController.step`, then the torque commands; telemetry (of the first axis)
after the commands, so it never delays them.  The drives are enabled at start, and
whatever ends the loop (duration, signal, fault, bus error), the last frames of each axis
are a zero-torque command and a disable request.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from drive.core.controller import AdaptiveController
from drive.errors import DriveError, FrameError, SafetyFault
from drive.protocol.codec import Codec, Telemetry
from drive.protocol.profile import DriveProfile, Event, Frame, Position
from drive.runtime.settings import DriveSettings
from drive.runtime.timing import RealtimeSetup, percentiles_us, sleep_until


class BusFault(DriveError):
    """The bus failed (python-can operation error, server gone)."""


@dataclass
class LoopStats:
    """Counters of a run; tracking errors are summarised over the last 20 % of ticks."""

    ticks: int = 0
    overruns: int = 0
    invalid_frames: int = 0
    feedback_lost: int = 0
    jitter_ns: list[int] = field(default_factory=list)
    compute_ns: list[int] = field(default_factory=list)  # feedback received -> command encoded
    latency_ns: list[int] = field(default_factory=list)  # feedback received -> command sent
    stop_reason: str = ""
    drive_fault: str | None = None
    saturation_reports: int = 0  # status frames whose applied torque differs from the command
    last_saturation: str = ""

    def summary(self, axes: list[Axis]) -> dict[str, Any]:
        jitter = percentiles_us(self.jitter_ns)
        compute = percentiles_us(self.compute_ns)
        latency = percentiles_us(self.latency_ns)
        out = {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "invalid_frames": self.invalid_frames,
            "feedback_lost": self.feedback_lost,
            "jitter_p50_us": jitter["p50"],
            "jitter_p99_us": jitter["p99"],
            "jitter_max_us": jitter["max"],
            "tick_compute_p50_us": compute["p50"],
            "tick_compute_p99_us": compute["p99"],
            "rx_to_tx_p50_us": latency["p50"],
            "rx_to_tx_p99_us": latency["p99"],
            **axes[0].summary(),
            "stop_reason": self.stop_reason,
            "drive_fault": self.drive_fault,
            "saturation_reports": self.saturation_reports,
            "saturation": self.last_saturation or None,
        }
        if len(axes) > 1:
            out["axes"] = {axis.name: axis.summary() for axis in axes}
        return out


class Axis:
    """One drive and its controller; the loop runs a list of them on one bus."""

    def __init__(self, profile: DriveProfile, controller: AdaptiveController, name: str = "axis0") -> None:
        profile.check_torque_limit(controller.limit)
        probe = 0.123456789
        if controller.as_sent(probe) != profile.quantize(probe):
            raise ValueError(
                f"{name}: the controller rounds its command to {controller.as_sent(probe)!r}, the "
                f"{profile.name} drive decodes {profile.quantize(probe)!r}: the observer must be fed "
                "what the drive decodes"
            )
        self.name = name
        self.profile = profile
        self.ctrl = controller
        self.position: float | None = None  # latest valid position not yet used
        self.last_position: float | None = None
        self.state = ""
        self.recent_torques: deque[float] = deque(maxlen=4)
        self.tracking: list[float] = []

    def summary(self) -> dict[str, Any]:
        obs = self.ctrl.observer
        tail = np.asarray(self.tracking[int(0.8 * len(self.tracking)) :])
        return {
            "theta1_hat": obs.theta1_hat,
            "theta2_hat": obs.theta2_hat,
            "rms_tracking_error": float(np.sqrt(np.mean(tail * tail))) if tail.size else math.nan,
            "max_tracking_error": float(np.max(np.abs(tail))) if tail.size else math.nan,
        }


class ControlLoop:
    """Runs one controller per axis against its drive on ``bus``, through the drives' profiles.

    ``axes`` is a list of :class:`Axis`, or one profile with ``controller`` for a single
    axis.  ``telemetry``, the built-in DBC's codec, encodes the first axis's telemetry
    frames (``telemetry_every`` ticks apart); ``None`` sends none.
    """

    def __init__(
        self,
        settings: DriveSettings,
        bus: can.BusABC,
        axes: list[Axis] | DriveProfile,
        controller: AdaptiveController | None = None,
        log: Callable[[can.Message], None] | None = None,
        stop: threading.Event | None = None,
        telemetry: Codec | None = None,
    ) -> None:
        if isinstance(axes, DriveProfile):
            if controller is None:
                raise TypeError("a single profile needs its controller")
            axes = [Axis(axes, controller)]
        if not axes:
            raise ValueError("no axis to control")
        self.settings = settings
        self.bus = bus
        self.axes = axes
        self.telemetry = telemetry
        self.log = log
        self.stop = stop or threading.Event()
        self.stats = LoopStats()
        self.dt_ns = round(1e9 / settings.rate_hz)
        # a lost frame or two must not look like a jump: allow a few samples' travel
        self.max_step = settings.max_speed * settings.dt * 4
        self.t_rx = 0  # when the last frame was received

    @property
    def ctrl(self) -> AdaptiveController:
        return self.axes[0].ctrl

    @property
    def profile(self) -> DriveProfile:
        return self.axes[0].profile

    # --- frames ------------------------------------------------------------------------

    def _send(self, arbitration_id: int, data: bytes) -> None:
        msg = can.Message(
            timestamp=time.time(), arbitration_id=arbitration_id, data=data, is_extended_id=False, is_rx=False
        )
        try:
            self.bus.send(msg)
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            raise BusFault(
                f"sending {self.profile.message_name(arbitration_id)} failed: {type(exc).__name__}: {exc}"
            ) from exc
        if self.log is not None:
            self.log(msg)

    def _receive(self, timeout: float) -> can.Message | None:
        try:
            msg = self.bus.recv(timeout)
            self.t_rx = time.perf_counter_ns()
        except Exception as exc:  # any backend's failure, e.g. a remote bus whose server is gone
            raise BusFault(f"receiving failed, the bus is gone: {type(exc).__name__}: {exc}") from exc
        if msg is not None and self.log is not None:
            self.log(msg)
        return msg

    def _handle(self, msg: can.Message) -> bool:
        """Take in one received frame; True if it was a fresh valid position of an axis."""
        if msg.is_error_frame or msg.is_remote_frame:
            return False
        for axis in self.axes:
            try:
                event = axis.profile.handle(msg)
            except FrameError:
                self.stats.invalid_frames += 1
                return False
            for arb, data in axis.profile.outbox():  # a state machine's answer
                self._send(arb, data)
            if event is not None:
                return self._event(axis, event)
        return False

    def _event(self, axis: Axis, event: Event) -> bool:
        if isinstance(event, Position):
            if event.state is not None:
                self._event(axis, event.state)
            self.stats.feedback_lost = sum(a.profile.lost for a in self.axes)
            position = event.value
            last = axis.last_position
            if last is not None and abs(position - last) > self.max_step:
                raise SafetyFault(
                    f"encoder jumped by {position - last:.4g} rad in one sample "
                    f"(more than max_speed = {self.settings.max_speed:g} rad/s)" + self._which(axis)
                )
            axis.position = axis.last_position = position
            return True
        axis.state = event.state
        if event.applied_torque is not None:
            self._check_saturation(axis, event.state, event.applied_torque)
        if event.state == "Fault":
            self.stats.drive_fault = event.fault
            raise SafetyFault(f"the drive reports a fault: {event.fault}" + self._which(axis))
        return False

    def _which(self, axis: Axis) -> str:
        return f" ({axis.name})" if len(self.axes) > 1 else ""

    def _check_saturation(self, axis: Axis, state: str, applied_torque: float) -> None:
        # The status answers one of the last few commands (the drive's clock is its own);
        # saturation is an applied torque below every one of them in magnitude.
        applied = abs(applied_torque)
        recent = axis.recent_torques
        if (
            state == "Enabled"
            and len(recent) == recent.maxlen
            and all(applied < abs(c) * 0.99 - 1e-3 for c in recent)
        ):
            self.stats.saturation_reports += 1
            self.stats.last_saturation = (
                f"the drive applied {applied_torque:.4g} N m for a command of {axis.ctrl.torque:.4g}"
                + self._which(axis)
            )

    # --- sequence ----------------------------------------------------------------------

    def _states(self, wanted: tuple[str, ...]) -> bool:
        return all(axis.state in wanted for axis in self.axes)

    def enable(self) -> None:
        """Bring every drive to torque control and wait until each says so."""
        for axis in self.axes:
            axis.state = ""
            for arb, data in axis.profile.startup():
                self._send(arb, data)
        deadline = time.monotonic() + self.settings.enable_timeout_s
        while not self._states(("Enabled",)):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                late = [a.name for a in self.axes if a.state != "Enabled"]
                raise SafetyFault(
                    f"the drive did not report Enabled within {self.settings.enable_timeout_s:g} s"
                    + (f" ({', '.join(late)})" if len(self.axes) > 1 else "")
                )
            msg = self._receive(remaining)
            if msg is not None:
                self._handle(msg)

    def safe_stop(self, acknowledge_s: float = 0.2) -> None:
        """Zero torque, then disable, every axis; then log the drives' answers until each
        reports Disabled (or Fault), for at most ``acknowledge_s``.  Best effort: a dead
        bus cannot take them."""
        try:
            for axis in self.axes:
                for arb, data in axis.profile.shutdown():
                    self._send(arb, data)
                axis.recent_torques.append(0.0)  # the stop's command, which the drive will report
                axis.state = ""
            deadline = time.monotonic() + acknowledge_s
            while not self._states(("Disabled", "Fault")) and time.monotonic() < deadline:
                msg = self._receive(max(0.0, deadline - time.monotonic()))
                if msg is not None:
                    with contextlib.suppress(SafetyFault):
                        self._handle(msg)
        except BusFault as exc:
            self.stats.stop_reason += f"; zero torque not delivered: {exc}"

    def run(self) -> dict[str, Any]:
        """Enable, run until the duration, a stop or a fault, then safe-stop.

        Returns the summary; ``summary["error"]`` holds what stopped the loop early, if
        anything did (a safety fault or a bus failure), else ``None``.
        """
        s = self.settings
        ticks = None if s.duration_s is None else round(s.duration_s * s.rate_hz)
        rt = RealtimeSetup(s.realtime.gc_freeze, s.realtime.fifo_priority, s.realtime.cpu)
        error: BaseException | None = None
        try:
            with rt:
                self.enable()
                if s.clock == "drive":
                    self._run_drive_clocked(ticks)
                else:
                    self._run_local_clock(ticks)
            if not self.stats.stop_reason:
                self.stats.stop_reason = "stopped" if self.stop.is_set() else "duration reached"
        except (SafetyFault, BusFault) as exc:
            self.stats.stop_reason = str(exc)
            error = exc
        finally:
            self.safe_stop()
        summary = self.stats.summary(self.axes)
        summary["notes"] = rt.notes
        summary["error"] = None if error is None else str(error)
        return summary

    def _tick(self, t_in: int) -> None:
        """One tick of every axis; ``t_in`` is when the last feedback arrived (or the wake-up).

        An axis without a fresh position (local clock only) holds its last one.
        """
        frames: list[Frame] = []
        for axis in self.axes:
            position = axis.position if axis.position is not None else axis.last_position
            assert position is not None  # every axis had a first position before the first tick
            axis.position = None
            torque = axis.ctrl.step(position)
            axis.recent_torques.append(torque)
            frames += axis.profile.command(torque)
        encoded = time.perf_counter_ns()
        for arb, data in frames:
            self._send(arb, data)
        sent = time.perf_counter_ns()
        st = self.stats
        st.compute_ns.append(encoded - t_in)
        st.latency_ns.append(sent - t_in)
        if sent - t_in > self.dt_ns:
            st.overruns += 1
        st.ticks += 1
        for axis in self.axes:
            axis.tracking.append(axis.ctrl.tracking_error)
        ctrl = self.ctrl
        every = self.settings.telemetry_every
        if every and self.telemetry is not None and ctrl.tick % every == 0:
            obs = ctrl.observer
            tel = Telemetry(
                obs.x2hat,
                ctrl.tracking_error,
                obs.theta1_hat,
                obs.theta2_hat,
                ctrl.excitation.level,
                ctrl.tick - 1,
            )
            for arb, data in self.telemetry.encode_telemetry(tel):
                self._send(arb, data)

    def _fresh(self) -> bool:
        return all(axis.position is not None for axis in self.axes)

    def _wait_feedback(self, timeout_s: float) -> None:
        """Block until every axis has a fresh valid position."""
        deadline = time.monotonic() + timeout_s
        while not self._fresh():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                missing = [a.name for a in self.axes if a.position is None]
                raise SafetyFault(
                    f"no valid encoder feedback for {timeout_s * 1e3:.0f} ms "
                    f"({self.settings.feedback_timeout_ticks} ticks)"
                    + (f" from {', '.join(missing)}" if len(self.axes) > 1 else "")
                    + "; torque set to zero"
                )
            msg = self._receive(remaining)
            if msg is not None:
                self._handle(msg)

    def _run_drive_clocked(self, ticks: int | None) -> None:
        timeout = self.settings.feedback_timeout_ticks * self.settings.dt
        first = max(timeout, self.settings.enable_timeout_s)
        last_in = None
        k = 0
        while (ticks is None or k < ticks) and not self.stop.is_set():
            self._wait_feedback(first if k == 0 else timeout)
            t_in = self.t_rx
            if last_in is not None:
                self.stats.jitter_ns.append(abs(t_in - last_in - self.dt_ns))
            last_in = t_in
            self._tick(t_in)
            k += 1

    def _run_local_clock(self, ticks: int | None) -> None:
        missed = 0
        limit = self.settings.feedback_timeout_ticks
        self._wait_feedback(max(self.settings.enable_timeout_s, limit * self.settings.dt))
        start = time.perf_counter_ns()
        k = 0
        while (ticks is None or k < ticks) and not self.stop.is_set():
            deadline = start + k * self.dt_ns
            woke = sleep_until(deadline)
            self.stats.jitter_ns.append(woke - deadline)
            while (msg := self._receive(0.0)) is not None:
                self._handle(msg)
            if self._fresh():
                missed = 0
            else:
                missed += 1
                if missed > limit:
                    raise SafetyFault(f"no valid encoder feedback for {missed} ticks; torque set to zero")
            self._tick(woke)
            k += 1
