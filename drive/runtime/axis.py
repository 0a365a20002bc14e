"""One drive and its controller, on the drive's time.

Every position is placed at the drive's sample; the controller observes it with the
number of samples since the previous one and the torque the drive held over them
(:class:`drive.core.timeline.AppliedTorques`), and the command answers that sample.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from drive.core.controller import AdaptiveController
from drive.core.timeline import AppliedTorques
from drive.errors import ConfigError
from drive.protocol.profile import DriveProfile, Frame, Position
from drive.protocol.states import DriveState
from drive.runtime.streaming import TailRms


@dataclass
class AxisSummary:
    """One axis at the end of a run: its estimates, tracking (over the last 20 % of the
    answered samples) and drive time."""

    theta1_hat: float = math.nan
    theta2_hat: float = math.nan
    rms_tracking_error: float = math.nan
    max_tracking_error: float = math.nan
    last_sample: int | None = None
    drive_sample: int | None = None  # where the drive's clock stopped, when it did
    samples_lost: int = 0
    torque_inferred_samples: int = 0
    envelope_braking: int = 0
    # the position terms' estimates (controller.terms), N m: load, gravity's sin and cos, cogging's
    terms: dict[str, float] | None = None


class Axis:
    def __init__(
        self, profile: DriveProfile, controller: AdaptiveController, name: str = "axis0", in_flight: int = 50
    ) -> None:
        """``in_flight``: how many of the last commands a report of the applied torque that
        does not say which it is about may be about (the feedback timeout, in ticks: a
        drive or host that late has stopped the run anyway)."""
        profile.check_torque_limit(controller.limit)
        probe = 0.123456789
        if controller.as_sent(probe) != profile.quantize(probe):
            raise ConfigError(
                f"{name}: the controller rounds its command to {controller.as_sent(probe)!r}, the "
                f"{profile.name} drive decodes {profile.quantize(probe)!r}: the observer must be fed "
                "what the drive decodes"
            )
        self.name = name
        self.profile = profile
        self.ctrl = controller
        self.timeline = AppliedTorques(profile.hold)
        self.sample: int | None = None  # drive sample of the last position observed
        self.t_rx = 0  # when the last position observed arrived (perf counter, ns)
        self.first: tuple[int, int] | None = None  # (sample, t_rx) of the first position observed
        self.newest_trusted_sample = -1  # of the drive samples it told of (a position or status trusted)
        self.stopped_at = -1  # newest_trusted_sample when the run stopped
        self.answered: int | None = None  # sample the last command answered
        self.answered_in = -1  # the loop's tick that answered it
        self.out_end = 0  # where its frames of this tick end in its bus's list of them
        # where the drive discards a command that came after its window (CiA 402's 0x1007)
        # and holds the last that came in it: the commands since the newest one that surely
        # came in time (the loop counts them), any of which the drive may hold
        self.since_in_window = 0
        self.awaiting_answer = False  # a position observed and not answered yet
        self.command_unrecorded = False  # a command sent and not recorded by keep() yet
        self.pending: Position | None = None  # the newest position received before the run
        self.arrivals: deque[int] = deque(maxlen=16)  # of positions placed by arrival, before the run
        self.state: DriveState | None = None  # as the drive last said it; None: not yet
        self.fault = ""  # the fault it last said, with the state
        self.applied = math.nan  # N m: the torque it last reported applying (NaN: none yet)
        self.samples_lost = 0  # drive samples with no position (lost or refused frames)
        self.tracking = TailRms()  # the tracking error of each answered sample, in fixed memory
        self.recent: deque[float] = deque(maxlen=max(1, in_flight))  # the last commands, newest last
        self.kept = 0  # commands sent in all (recent holds the last of them)
        self.lane = 0  # which of the loop's buses it is on (ControlLoop.lanes)

    def place(self, event: Position) -> int:
        """The drive sample of ``event``: its own, else the next one (a profile that cannot
        tell the drive's time counts every position one sample)."""
        if event.sample is not None:
            return event.sample
        last = self.sample
        return 0 if last is None else last + 1

    def observe(self, event: Position, sample: int) -> int:
        """Step the observer to ``sample``; the samples since the last position."""
        last = self.sample
        if event.applied_age is not None:
            self.timeline.report(sample - 1, event.applied_age)  # may raise ForeignCommand
        if last is None:
            self.ctrl.observe(event.value)
            n = 0
        else:
            n = sample - last
            self.ctrl.observe(event.value, n, self.timeline.torque_sum(last, sample))
            self.samples_lost += n - 1
        self.sample = sample
        self.awaiting_answer = True
        return n

    def answer(self) -> list[Frame]:
        """The command answering the last observed sample; :meth:`keep` it once sent."""
        assert self.sample is not None
        frames = self.profile.command(self.ctrl.command(), self.sample)
        self.answered = self.sample
        self.awaiting_answer = False
        self.command_unrecorded = True
        return frames

    def zero(self, sample: int) -> list[Frame]:
        """A zero torque answering ``sample`` before the run, kept in the timeline (the drive
        reports what it applied by the sample it answers)."""
        self.timeline.command(sample, 0.0)
        return self.profile.command(0.0, sample)

    def keep(self) -> None:
        """What the axis keeps of the command it answered with, once it went out (the
        command waits for none of it)."""
        assert self.answered is not None
        self.command_unrecorded = False
        torque = self.ctrl.torque
        self.timeline.command(self.answered, torque)
        self.tracking.add(self.ctrl.tracking_error)
        self.recent.append(torque)
        self.kept += 1

    def nearest_command(self, applied: float, tol: float, among: int = 0, band: float = 0.0) -> float | None:
        """Of the last commands (the last ``among``, where not 0), one within ``tol`` of
        ``applied`` (the newest first: mostly the first looked at), else the nearest: where
        a protocol does not say which command a report of the applied torque is about, it
        is about one of those in flight, or of one since the newest that surely came within
        the drive's window (:attr:`since_in_window`).  Before ``among`` commands went out, a
        report of zero (within ``tol`` and twice the measurement's ``band``) may be of the one
        before the first, the zero the drive held since its start-up: the nearest.  None where the drive
        may hold a command older than those remembered: no report can be judged then."""
        recent = self.recent
        n = len(recent)
        if 0 < among <= self.since_in_window:
            among = self.since_in_window + 1
        best = None
        oldest = n - among if 0 < among < n else 0
        for i in range(n - 1, oldest - 1, -1):  # by index: no iterator made a report (compiled)
            torque = recent[i]
            if abs(torque - applied) <= tol:
                return torque
            if best is None or abs(torque - applied) < abs(best - applied):
                best = torque
        # the zero is one more command the drive may hold: taken where it is the nearest
        zero_held = self.kept < (among or recent.maxlen or 0) and abs(applied) <= tol + 2.0 * band
        if zero_held and (best is None or abs(applied) <= abs(best - applied)):
            return 0.0
        if among > n and self.kept > n:  # late ticks for longer than recent remembers
            return None
        return best

    def summary(self) -> AxisSummary:
        obs = self.ctrl.observer
        rms, largest = self.tracking.tail(0.2)
        return AxisSummary(
            theta1_hat=obs.theta1_hat,
            theta2_hat=obs.theta2_hat,
            rms_tracking_error=rms,
            max_tracking_error=largest,
            last_sample=self.sample,
            drive_sample=self.stopped_at if self.stopped_at >= 0 else None,
            samples_lost=self.samples_lost,
            torque_inferred_samples=self.timeline.inferred,
            envelope_braking=0 if self.ctrl.envelope is None else self.ctrl.envelope.braking,
            terms=self._terms(),
        )

    def _terms(self) -> dict[str, float] | None:
        ctrl = self.ctrl
        terms, config = ctrl.terms, ctrl.config.terms
        if terms is None or config is None:
            return None
        return config.said(terms.estimates, ctrl.inertia)
