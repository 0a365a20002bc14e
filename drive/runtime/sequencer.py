"""Enable every drive, and stop them all safely whatever ended the run."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from drive.errors import BusFault, ForeignSender, SafetyFault
from drive.protocol.profile import Frame
from drive.protocol.states import DriveState
from drive.runtime.axis import Axis
from drive.runtime.lanes import Lane
from drive.runtime.loop import ControlLoop

CADENCE_SEEN = 8  # positions timed before the run, where they carry no sample count
CLEAR = (DriveState.DISABLED, DriveState.ENABLED)  # no fault
STOPPED = (DriveState.DISABLED, DriveState.FAULT)  # no torque


def _send(loop: ControlLoop, axis: Axis, frames: list[tuple[int, bytes]]) -> None:
    port = loop.port_of(axis)
    t = 0.0
    for arb, data in frames:
        t = port.send(arb, data)
    if frames and axis.profile.polls:  # its replies told apart by their time, as the tick's are
        axis.profile.stamp(t)


class AnotherMaster(ForeignSender):
    """Heard before this controller sent anything: it leaves the drive to that master."""


#: what became of the zero torque where the run never began: nothing was sent
LEFT_ALONE = "no zero torque sent: this controller sent nothing and left the drive to the other master"


def listen(loop: ControlLoop, seconds: float) -> None:
    """Before anything is sent: hear the bus for ``seconds``.  A frame on an id this
    controller sends is another master's (a controller already running, a PLC), and
    :class:`AnotherMaster` says so; what else comes is taken as at any time (a drive's
    heartbeat, its state).  Two controllers started in the same instant both hear nothing
    here, and then each stops at the other's first frame, as in a run."""
    now = loop.clock.ns
    deadline = now() + round(seconds * 1e9)
    while (left := deadline - now()) > 0:
        try:
            loop.receive(left * 1e-9)
        except ForeignSender as exc:
            raise AnotherMaster(f"before it sent anything, {exc}: the run did not start") from None
        except SafetyFault:  # the drive's own state (a fault from before): the start-up reads it again
            pass


def enable(loop: ControlLoop, timeout_s: float, clear_faults: bool = False) -> None:
    """Bring every drive to torque control and wait until each says so; then the run starts.

    A drive in fault from before is cleared only with ``clear_faults``; else the run does
    not start, and the message says how to clear it.
    """
    after: dict[str, int] = {}  # axis: when (ns) the rest of its start-up goes out
    for axis in loop.axes:
        _start(loop, axis, after)
    # until the run starts, a drive whose watchdog runs from the request on is fed (not a
    # lockstep peer, whose samples, watchdog's included, pass by the commands alone)
    if loop.supervisor.wall_time:
        loop.set_feeding(lambda axis: axis.profile.feeding())
    try:
        _enable(loop, timeout_s, clear_faults, after)
    finally:
        loop.set_feeding(None)


def _start(loop: ControlLoop, axis: Axis, after: dict[str, int], frames: list[Frame] | None = None) -> None:
    """``frames`` then the axis's start-up; where it waits midway (a zero written to flash),
    the wait is said, and its end noted in ``after``."""
    axis.state = None
    profile = axis.profile
    _send(loop, axis, (frames or []) + profile.startup())
    if profile.startup_wait_s > 0.0:
        after[axis.name] = loop.clock.ns() + round(profile.startup_wait_s * 1e9)
        if loop.note is not None:
            loop.note(f"{axis.name}: {profile.startup_wait_for}")


def _enable(loop: ControlLoop, timeout_s: float, clear_faults: bool, after: dict[str, int]) -> None:
    cleared: set[str] = set()  # axes asked to clear their fault
    recovered: set[str] = set()  # of those, the ones that reported a state other than Fault since
    now = loop.clock.ns
    # the timeout counts from the last frame of the start-up: a wait midway is not the drive's
    deadline = now() + round(timeout_s * 1e9) + max([0, *(at - now() for at in after.values())])
    by_name = {axis.name: axis for axis in loop.axes}
    fed: dict[str, int] = {}  # axis: when _hold last sent it a zero (ns)
    while not all(axis.state == DriveState.ENABLED for axis in loop.axes):
        if loop.stop.is_set():  # asked to stop before the run began: the safe stop follows
            return
        for name, at in list(after.items()):
            if now() >= at:
                del after[name]
                _send(loop, by_name[name], by_name[name].profile.startup_after())
        remaining = (deadline - now()) * 1e-9
        if remaining <= 0:
            several = len(loop.axes) > 1
            said = [
                ": ".join(filter(None, (a.name if several else "", a.profile.waiting_for)))
                for a in loop.axes
                if a.state != DriveState.ENABLED
            ]
            counts = loop.supervisor.counts
            if counts.invalid_frames:  # what it did send, where it was refused
                said.append(f"{counts.invalid_frames} of its frames refused, the last: {counts.last_refused}")
            detail = "; ".join(filter(None, said))
            raise SafetyFault(
                f"the drive did not report Enabled within {timeout_s:g} s"
                + (f" ({detail})" if detail else "")
            )
        try:
            _hold(loop, fed)
            loop.wait(min([remaining, *((at - now()) * 1e-9 for at in after.values())]))
        except SafetyFault:
            if any(
                a.state == DriveState.FAULT and a.name in cleared - recovered and not a.profile.resets_itself
                for a in loop.axes
            ):
                continue  # a state sent before the drive took the clear request
            faulted = [a for a in loop.axes if a.state == DriveState.FAULT and a.name not in cleared]
            fault = loop.supervisor.counts.drive_fault
            if not faulted:
                raise
            requests = [axis.profile.clear_fault() for axis in faulted] if clear_faults else []
            if not requests or not all(requests):
                which = f" {', '.join(a.name for a in faulted)}" if len(loop.axes) > 1 else ""
                raise SafetyFault(
                    f"the drive{which} is in fault from before this run ({fault}): clear it with "
                    "'drive clear-fault --config FILE', or set clear_faults: true"
                ) from None
            for axis, frames in zip(faulted, requests, strict=True):
                cleared.add(axis.name)
                _start(loop, axis, after, frames)
            loop.supervisor.counts.drive_fault = None
        recovered |= {
            a.name
            for a in loop.axes
            if a.name in cleared and a.state in (DriveState.DISABLED, DriveState.ENABLED)
        }
    if not loop.cycle:  # positions on the drive's own clock: as often as the loop ticks?
        for axis in loop.axes:  # timed from Enabled on: not the answers to the start-up's requests
            axis.arrivals.clear()
        while now() < deadline and any(
            a.profile.placed_by_arrival and len(a.arrivals) < CADENCE_SEEN for a in loop.axes
        ):
            _hold(loop, fed)
            loop.wait((deadline - now()) * 1e-9)
        for axis in loop.axes:
            dt = loop.dt_ns * 1e-9
            advice = axis.profile.position_rate_advice(dt * 1e3)
            loop.supervisor.cadence(axis.name, list(axis.arrivals), dt, advice)
    loop.supervisor.running = True
    for axis in loop.axes:  # the newest position so far is the run's first
        if axis.pending is not None:
            loop.observe(axis, axis.pending)
            axis.pending = None


def _hold(loop: ControlLoop, fed: dict[str, int]) -> None:
    """Several buses come up each at its own pace (an ODrive says Enabled in its next
    heartbeat, 100 ms on): a drive that said it already, and whose profile does not feed
    it, is sent a zero torque for its newest sample every period until the run starts, so
    that its watchdog does not expire meanwhile (the built-in drive's latched Watchdog
    while two ODrives on another bus came up)."""
    if len(loop.lanes) == 1 or not loop.supervisor.wall_time:  # a lockstep peer's watchdog waits
        return
    t = loop.clock.ns()
    for axis in loop.axes:
        pending = axis.pending
        if axis.state != DriveState.ENABLED or pending is None or pending.sample is None:
            continue
        if t - fed.get(axis.name, 0) >= loop.dt_ns and not axis.profile.feeding():
            fed[axis.name] = t
            _send(loop, axis, axis.zero(pending.sample))


def clear_fault(loop: ControlLoop, timeout_s: float) -> list[tuple[str, DriveState | None]]:
    """Ask every drive to clear its fault; the axes not clear after ``timeout_s``, each with
    the state it reports (None if it did not answer)."""
    for axis in loop.axes:
        axis.state = None
        _send(loop, axis, axis.profile.clear_fault())
    now = loop.clock.ns
    deadline = now() + round(timeout_s * 1e9)
    while now() < deadline and not all(a.state in CLEAR for a in loop.axes):
        with contextlib.suppress(SafetyFault):
            loop.wait(max(0.0, (deadline - now()) * 1e-9))
    return [(a.name, a.state) for a in loop.axes if a.state not in CLEAR]


@dataclass(frozen=True)
class StopOutcome:
    """What became of the safe stop's zero torque: ``delivered``, the bus took every frame
    of it; ``acknowledged``, every drive then reported Disabled or Fault; ``text`` says it,
    with why not where it was not."""

    delivered: bool
    acknowledged: bool
    text: str


def safe_stop(loop: ControlLoop, acknowledge_s: float = 0.2) -> StopOutcome:
    """Zero torque, then disable, every axis; then log the drives' answers until each
    reports Disabled (or Fault), for at most ``acknowledge_s``.  Best effort: a dead bus
    cannot take them, and the outcome says so."""
    try:
        return _safe_stop(loop, acknowledge_s)
    finally:
        for lane in loop.lanes:  # the stop's frames, repeated after each SYNC, are done with
            lane.after_cycle = []


def _safe_stop(loop: ControlLoop, acknowledge_s: float) -> StopOutcome:
    loop.supervisor.running = False
    failures = [lane.port.counts.send_failures for lane in loop.lanes]
    stops = [[f for axis in lane.axes for f in axis.profile.shutdown()] for lane in loop.lanes]
    for axis in loop.axes:
        axis.state = None
    undelivered = [_stop_bus(loop, lane, frames) for lane, frames in zip(loop.lanes, stops, strict=True)]
    if loop.cycle:
        try:
            loop.send_cycle()
        except BusFault as exc:
            undelivered.append(str(exc))
    for i, (lane, was) in enumerate(zip(loop.lanes, failures, strict=True)):
        if lane.port.counts.send_failures > was and not undelivered[i]:  # given up, not raised
            undelivered[i] = _on(loop, lane, lane.port.send_error)
    said = "; ".join(filter(None, undelivered))
    if said:
        return StopOutcome(False, False, f"zero torque not delivered: {said}")
    return _acknowledged(loop, acknowledge_s)


def _on(loop: ControlLoop, lane: Lane, text: str) -> str:
    return f"{text} ({lane.name})" if len(loop.lanes) > 1 else text


def _stop_bus(loop: ControlLoop, lane: Lane, frames: list[Frame]) -> str:
    """The stop's frames on one bus ("" where it took them, else why not): a bus that fails
    keeps no other bus's drives from being stopped."""
    try:
        if lane.cycle:
            # a SYNC-clocked drive takes a PDO that came in the window after a SYNC (0x1007)
            # at the next SYNC, and discards one that came later: the stop goes out right
            # after a SYNC, and after each one until the drives say they stopped (sent at a
            # random moment, it came after the window, was discarded, and the drive faulted
            # on its RPDO timeout)
            lane.after_cycle = frames  # sent with the cycle frames, by send_cycle
        else:
            for arb, data in frames:
                lane.port.send(arb, data)
    except BusFault as exc:
        return _on(loop, lane, str(exc))
    return ""


def _acknowledged(loop: ControlLoop, acknowledge_s: float) -> StopOutcome:
    """The stop's zero sent: the drives' answers, until each said it stopped."""
    now = loop.clock.ns
    deadline = now() + round(acknowledge_s * 1e9)
    done = (DriveState.DISABLED, DriveState.FAULT)
    try:
        while not all(axis.state in done for axis in loop.axes) and now() < deadline:
            with contextlib.suppress(SafetyFault):
                loop.wait(max(0.0, (deadline - now()) * 1e-9))
        for lane in loop.lanes:  # each said it stopped (or the time is up)
            lane.after_cycle = []
        # what the drive sends after its answer (to the stop's requests, queued behind older
        # states) goes in the log too, until it falls silent or the time is up
        while now() < deadline:
            with contextlib.suppress(SafetyFault):
                if not loop.wait(min(0.02, max(0.0, (deadline - now()) * 1e-9))):
                    break
    except BusFault as exc:
        return StopOutcome(True, False, f"zero torque sent, its acknowledgement not received: {exc}")
    silent = [axis.name for axis in loop.axes if axis.state not in done]
    if silent:
        said = f"zero torque sent, not acknowledged within {acknowledge_s:g} s by {', '.join(silent)}"
        return StopOutcome(True, False, said)
    said = ", ".join(f"{axis.name} {axis.state}" for axis in loop.axes)
    return StopOutcome(True, True, f"zero torque delivered and acknowledged ({said})")
