"""What the loop must not trust, judged without I/O: events in, faults out.

Each check raises :class:`SafetyFault` with the sentence the user will read, or counts
what it tolerates.  The supervisor watches:

- the E2E state machine of every received message (:class:`E2EWindow`, by id);
- encoder jumps (a step implying more than ``max_speed``) and gaps in drive time longer
  than the feedback timeout;
- the drive's state: a fault at any time, and anything but Enabled while running;
- the torque the drive says it applied against the command it answered: less, same sign,
  is saturation (reported); more, or the other sign, is someone else's torque; beyond
  the controller's limit is a fault either way.  Where the drive measures that torque
  (from its currents: noise, a current loop's lag), a band says how far a measurement
  may stray: another sender is one sample beyond twice the band, or the mean of the last
  ``DRIFT_WINDOW`` beyond half of it, which noise does not hold and a second sender's
  torque does.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from drive.errors import FrameError, SafetyFault
from drive.protocol.e2e import E2EStatus, E2EWindow
from drive.protocol.profile import State
from drive.protocol.states import DriveState

DRIFT_WINDOW = 16  # measured samples whose mean difference from the commands is judged


def torque_tolerance(resolution: float, torque: float) -> float:
    """How far a reported applied torque may be from the command it is about: a step of
    the signal, or float32's rounding."""
    return 1.5 * resolution + 1e-6 * abs(torque)


class DriftWindow:
    """The last ``DRIFT_WINDOW`` differences of a measured torque from its commands, and the
    commands, with the differences' running sum."""

    def __init__(self) -> None:
        self.differences = [0.0] * DRIFT_WINDOW
        self.commands = [0.0] * DRIFT_WINDOW
        self.n = 0  # reports taken since the last clear
        self.sum_differences = 0.0

    def add(self, difference: float, command: float) -> bool:
        """Take one report; whether the window is full."""
        i = self.n % DRIFT_WINDOW
        if self.n >= DRIFT_WINDOW:
            self.sum_differences -= self.differences[i]
        self.differences[i] = difference
        self.commands[i] = command
        self.sum_differences += difference
        self.n += 1
        return self.n >= DRIFT_WINDOW

    def means(self) -> tuple[float, float]:
        """The mean difference and the mean command, summed anew (no running rounding)."""
        return sum(self.differences) / DRIFT_WINDOW, sum(self.commands) / DRIFT_WINDOW

    def clear(self) -> None:
        self.n = 0
        self.sum_differences = 0.0


@dataclass
class SupervisorCounts:
    invalid_frames: int = 0  # refused: CRC, length, counter, sample order
    last_refused: str = ""  # why the newest of them was
    repeated_frames: int = 0  # refused as repetitions (discarded, not errors)
    saturation_reports: int = 0
    last_saturation: str = ""
    drive_fault: str | None = None
    by_message: dict[str, int] = field(default_factory=dict)  # refusals per message name


class Supervisor:
    def __init__(
        self,
        max_speed: float,
        dt: float,
        max_gap: int,
        e2e_window: int = 16,
        e2e_max_errors: int = 4,
        several_axes: bool = False,
        drive_time_is_wall_time: bool = True,
    ) -> None:
        """``drive_time_is_wall_time``: the drive's samples pass at ``dt`` of real time, so
        receive timestamps can witness a gap (not so for a lockstep peer, which steps at
        the pace of the programs: ``feedback_wait_s`` set)."""
        self.max_speed = max_speed
        self.dt = dt
        self.max_step = max_speed * dt  # rad per drive sample
        self.max_gap = max_gap
        self.e2e_window = e2e_window
        self.e2e_max_errors = e2e_max_errors
        self.several = several_axes
        self.wall_time = drive_time_is_wall_time
        self.windows: dict[int, E2EWindow] = {}
        self.counts = SupervisorCounts()
        self.running = False  # between a completed enable and the stop
        self._drift: dict[str, DriftWindow] = {}  # by axis: the last measured differences and commands

    def _where(self, axis: str) -> str:
        return f" ({axis})" if self.several else ""

    def _window(self, arbitration_id: int) -> E2EWindow:
        window = self.windows.get(arbitration_id)
        if window is None:
            window = self.windows[arbitration_id] = E2EWindow(self.e2e_window, self.e2e_max_errors)
        return window

    # --- frames ------------------------------------------------------------------------

    def refused(self, axis: str, arbitration_id: int, name: str, error: FrameError) -> None:
        c = self.counts
        if error.repeated:
            c.repeated_frames += 1
            return
        c.invalid_frames += 1
        c.last_refused = str(error)
        c.by_message[name] = c.by_message.get(name, 0) + 1
        window = self._window(arbitration_id)
        if not window.record(E2EStatus.ERROR):
            raise SafetyFault(
                f"{name}: {window.in_window} of the last {window.window} frames failed their checks "
                f"(last: {error}): the stream cannot be trusted" + self._where(axis)
            )

    def accepted(self, arbitration_id: int) -> None:
        window = self.windows.get(arbitration_id)
        if window is not None:  # a window opens with the first error; until then all is well
            window.record(E2EStatus.OK)

    # --- positions ---------------------------------------------------------------------

    def position(self, axis: str, samples: int, step: float, bus_s: float | None = None) -> None:
        """A position ``samples`` drive samples after the last one, ``step`` rad away,
        arriving ``bus_s`` seconds after it (receive timestamps; None if unknown)."""
        if samples > self.max_gap:
            self._jumped("position", axis, samples, bus_s)
            raise SafetyFault(
                f"no valid encoder feedback for {samples} drive samples (feedback_timeout_ticks = "
                f"{self.max_gap}): the bus was silent that long, or this position is another "
                "sender's" + self._where(axis)
            )
        if abs(step) > self.max_step * max(samples, 1):
            raise SafetyFault(
                f"encoder jumped by {step:.4g} rad in {samples} sample{'s' if samples != 1 else ''} "
                f"(more than max_speed = {self.max_speed:g} rad/s)" + self._where(axis)
            )

    def cadence(self, axis: str, arrivals_ns: list[int], dt: float, advice: str) -> None:
        """Before the run: positions that carry no sample count, from a drive that sends
        them on its own clock, arriving at ``arrivals_ns``; the loop wants one every ``dt``.
        Slower would make each position count as one sample where several passed;
        ``advice``: what the user should change, said in the stop."""
        if len(arrivals_ns) < 4:
            return
        # slow by the median gap and by the mean over the span alike: a stall of the sender
        # or the bus lengthens the mean alone, and the burst after it shortens the median
        gaps = sorted(b - a for a, b in itertools.pairwise(arrivals_ns))
        median = gaps[len(gaps) // 2] * 1e-9
        every = (arrivals_ns[-1] - arrivals_ns[0]) / (len(arrivals_ns) - 1) * 1e-9
        if min(median, every) > 1.5 * dt:
            raise SafetyFault(
                f"the drive sends a position every {every * 1e3:.1f} ms and rate_hz = {1 / dt:g} wants "
                f"one every {dt * 1e3:g} ms, so each would count as one sample where "
                f"{round(every / dt)} passed: {advice}, or set rate_hz = {1 / every:.0f}" + self._where(axis)
            )

    def behind(self, axis: str, samples: int, ours: bool = True) -> None:
        """The loop found ``samples`` positions at once; ``ours``: they had waited for this
        process (a stall of its own), else they came late, together."""
        if samples <= self.max_gap:
            return
        if ours:
            raise SafetyFault(
                f"the controller fell {samples} samples behind the drive (feedback_timeout_ticks = "
                f"{self.max_gap}): a stall of its own" + self._where(axis)
            )
        raise SafetyFault(
            f"{samples} drive samples of encoder feedback came at once, late (feedback_timeout_ticks "
            f"= {self.max_gap}): the drive, a gateway or the bus held them" + self._where(axis)
        )

    def silent_since(
        self, axis: str, last_sample: int | None, drive_sample: int, bus_s: float | None = None
    ) -> None:
        """The drive says it is at ``drive_sample`` (a status, ``bus_s`` seconds after the
        last position arrived); the last position was at ``last_sample``."""
        if last_sample is not None and drive_sample - last_sample > self.max_gap:
            self._jumped("status", axis, drive_sample - last_sample, bus_s)
            raise SafetyFault(
                f"no valid encoder feedback for {drive_sample - last_sample} drive samples "
                f"(feedback_timeout_ticks = {self.max_gap})" + self._where(axis)
            )

    def _jumped(self, what: str, axis: str, samples: int, bus_s: float | None) -> None:
        """A gap the bus did not see pass (by more than the feedback timeout) is not the
        drive's silence but a sample count that jumped."""
        claimed = samples * self.dt
        if self.wall_time and bus_s is not None and claimed > bus_s + self.max_gap * self.dt:
            raise SafetyFault(
                f"a {what} {samples} drive samples ({claimed * 1e3:.0f} ms) after the last position "
                f"came {bus_s * 1e3:.1f} ms after it: a sample count that jumped, not the drive's "
                "clock; another sender's or a corrupt frame" + self._where(axis)
            )

    # --- drive state and torque --------------------------------------------------------

    def state(self, axis: str, state: State) -> None:
        if state.state == DriveState.FAULT:
            self.counts.drive_fault = state.fault
            raise SafetyFault(f"the drive reports a fault: {state.fault}" + self._where(axis))
        if self.running and state.state != DriveState.ENABLED:
            raise SafetyFault(
                f"the drive left Enabled during the run: it reports {state.state}"
                + (f" ({state.detail})" if state.detail else "")
                + self._where(axis)
            )

    def applied(
        self,
        axis: str,
        expected: float,
        applied: float,
        limit: float,
        resolution: float,
        band: float = 0.0,
        clamps: bool = True,
        settling_from: float | None = None,
        or_else: str = "",
    ) -> None:
        """The drive applied ``applied`` N m where this controller's command said ``expected``;
        ``band``: how far the drive's measurement of it may stray (0: it reports the torque
        it applied, exactly); ``clamps``: whether the drive may apply less by its own limits
        (else less is a drive that stopped obeying); ``settling_from``: the command held
        before ``expected``, where the report may lag the step between them (it is judged
        against the torque nearest it on the way from the one to the other); ``or_else``:
        what else a torque not ours may be on this drive, said after "another sender"."""
        tol = torque_tolerance(resolution, expected)
        if abs(applied) > limit + tol + band:
            raise SafetyFault(
                f"the drive applied {applied:.4g} N m, beyond the torque limit {limit:g} N m"
                + self._where(axis)
            )
        if settling_from is not None:
            low, high = (settling_from, expected) if settling_from < expected else (expected, settling_from)
            expected = min(high, max(low, applied))  # the nearest on its way from the one to the other
        if band:
            self._drifted(axis, applied - expected, expected, band, clamps)
            tol += 2.0 * band
        if abs(applied - expected) <= tol:
            return
        if abs(applied) < abs(expected) and applied * expected >= 0.0:
            if not clamps:
                raise SafetyFault(
                    self._disobeyed(f"{applied:.4g} N m for a command of {expected:.4g}", band, axis)
                )
            self._saturated(axis, f"the drive applied {applied:.4g} N m for a command of {expected:.4g}")
            return
        raise SafetyFault(
            f"applied torque is not ours: the drive applied {applied:.4g} N m for a command of "
            f"{expected:.4g}: another sender on the bus{or_else}?" + self._where(axis)
        )

    def _disobeyed(self, said: str, band: float, axis: str) -> str:
        return (
            f"the drive stopped applying its commands: it reports {said} (its report strays by "
            f"{band:g} N m at most; a timeout in its firmware zeroes the command silently)"
            + self._where(axis)
        )

    def _saturated(self, axis: str, said: str) -> None:
        c = self.counts
        c.saturation_reports += 1
        c.last_saturation = said + self._where(axis)

    def _drifted(self, axis: str, difference: float, expected: float, band: float, clamps: bool) -> None:
        """The mean of the last measured differences: noise averages out, a second sender's
        torque stays.  Less torque than commanded, the same sign, is the drive's clamp."""
        window = self._drift.get(axis)
        if window is None:
            window = self._drift[axis] = DriftWindow()
        if not window.add(difference, expected):
            return
        if abs(window.sum_differences) <= 0.5 * band * DRIFT_WINDOW:  # running sums: O(1) a report
            return
        mean, command = window.means()  # exact, where it decides
        window.clear()
        if abs(mean) <= 0.5 * band:
            return
        if mean * command < 0.0 and abs(mean) <= abs(command):
            if not clamps:
                said = f"{command + mean:+.3g} N m on average for commands of {command:.4g}"
                raise SafetyFault(self._disobeyed(said, band, axis))
            self._saturated(
                axis, f"the drive applied {mean:+.3g} N m on average for commands of {command:.4g}"
            )
            return
        raise SafetyFault(
            f"applied torque is not ours: over the last {DRIFT_WINDOW} samples the drive applied "
            f"{mean:+.3g} N m on average beyond the commands (its measurement strays by {band:g} N m "
            "at most): another sender on the bus?" + self._where(axis)
        )
