"""moteus over CAN FD (profile moteus): mjbots's own ``moteus.Controller``, over its
python-can transport, against the emulated moteus (written from the register reference);
the loop, whose frames mjbots's package builds, against it; what a reply may not be."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import pytest

import drive as api
from drive.tuning.tune import tune
from tests.conftest import fault_from_before, lockstep_loop, monitor_view

moteus = pytest.importorskip("moteus")

MOTEUS = {"profile": "moteus", "node_id": 1}
FD_BUS = {"interface": "emulator", "channel": "default", "fd": True, "data_bitrate": 5_000_000}
LOCKSTEP = {
    **MOTEUS,
    "clock": "drive",
    "feedback_wait_s": 5.0,
    "controller": {"torque_limit": 10.0, "k1": 7.0},
}

# position mode as a torque command: no position, no velocity, no gains of its own
TORQUE_ONLY: dict[str, float] = {"position": math.nan, "velocity": 0.0, "kp_scale": 0.0, "kd_scale": 0.0}


def run(
    seconds: float, emulator: dict[str, Any] | None = None, log: Path | None = None, **settings: Any
) -> Any:
    """The loop against the emulated moteus on the in-process CAN FD bus, in lockstep."""
    keys = {"fd": True, "data_bitrate": 5_000_000, "torque_limit": 10.0, **MOTEUS, **(emulator or {})}
    return lockstep_loop(keys, {**LOCKSTEP, **settings}, seconds, log)


@pytest.fixture
def transport(monkeypatch: pytest.MonkeyPatch) -> Any:
    """mjbots's python-can transport on the emulated moteus (keys of its settings over the
    defaults); python-can's global defaults, which the transport sets (fd), restored after."""
    monkeypatch.setattr(can, "rc", dict(can.rc))
    opened = []

    def make(**emulator: Any) -> Any:
        opened.append(moteus.PythonCan(**FD_BUS, profile="moteus", node_id=1, torque_limit=2.0, **emulator))
        return opened[-1]

    yield make
    for t in opened:
        t.close()


def test_moteus_controller_drives_the_emulated_moteus_to_a_closed_loop_and_back(transport: Any) -> None:
    """As the firmware: each reply tells the state as its frame was parsed, and from stopped
    the drive passes modes 2 to 4 on the next frames before position mode."""
    c = moteus.Controller(id=1, transport=transport())

    async def session() -> list[Any]:
        replies = [await c.set_stop(query=True)]
        for _ in range(300):  # 0.3 s of its samples at 0.5 N m, kp_scale = kd_scale = 0
            replies.append(await c.set_position(**TORQUE_ONLY, feedforward_torque=0.5, query=True))
        replies.append(await c.set_stop(query=True))
        replies.append(await c.query())
        return replies

    replies = asyncio.run(session())
    modes = [r.values[moteus.Register.MODE] for r in replies]
    assert modes[:7] == [0, 0, 2, 3, 4, 10, 10]  # stop; the first position command's reply says stopped
    first, driven, stopped = replies[0].values, replies[-3].values, replies[-1].values
    assert first[moteus.Register.MODE] == moteus.Mode.STOPPED
    assert driven[moteus.Register.MODE] == moteus.Mode.POSITION and driven[moteus.Register.FAULT] == 0
    # the torque it measured: the command, within five of the measurement's 1 % sigma
    torques = [r.values[moteus.Register.TORQUE] for r in replies[200:-2]]
    assert sum(torques) / len(torques) == pytest.approx(0.5, abs=0.005)
    assert max(abs(t - 0.5) for t in torques) < 0.05
    # it turned the way the torque pushes, and told so in revolutions and Hz
    assert driven[moteus.Register.POSITION] > replies[5].values[moteus.Register.POSITION] + 0.001
    assert driven[moteus.Register.VELOCITY] > 0
    # the stop's own reply still says position mode; the query after it, stopped and no torque
    assert modes[-2] == moteus.Mode.POSITION
    assert stopped[moteus.Register.MODE] == moteus.Mode.STOPPED and stopped[moteus.Register.TORQUE] == 0.0


def test_moteus_controller_reads_a_fault_and_clears_it_with_a_stop(transport: Any) -> None:
    """The emulated drive faults by itself at its 50th sample: mjbots's package sees mode 1
    with fault 33 and raises its FaultError; its stop clears the fault."""
    c = moteus.Controller(id=1, transport=transport(faults={"start_s": 0.05, "drive_fault": True}))

    async def session() -> tuple[Any, Any, Any]:
        with pytest.raises(moteus.FaultError):
            await c.set_position_wait_complete(
                **TORQUE_ONLY,
                feedforward_torque=0.1,
                period_s=0.0,
            )
        faulted = await c.query()
        cleared = await c.set_stop(query=True)
        return faulted, cleared, await c.query()

    faulted, cleared, after = asyncio.run(session())
    assert (
        faulted.values[moteus.Register.MODE] == moteus.Mode.FAULT
        and faulted.values[moteus.Register.FAULT] == 33
    )
    assert cleared.values[moteus.Register.MODE] == moteus.Mode.FAULT  # as its stop was parsed
    assert (
        after.values[moteus.Register.MODE] == moteus.Mode.STOPPED and after.values[moteus.Register.FAULT] == 0
    )


def test_the_loop_runs_on_the_emulated_moteus_as_on_the_builtin_drive() -> None:
    mine = run(3.0)
    assert mine.error is None and mine.stop_reason == "duration reached" and mine.ticks == 3000
    assert mine.invalid_frames == 0 and mine.samples_lost == 0
    assert mine.zero_torque == "zero torque delivered and acknowledged (axis0 Disabled)"
    builtin = lockstep_loop(
        {"torque_limit": 10.0}, {k: v for k, v in LOCKSTEP.items() if k not in MOTEUS}, 3.0
    )
    # float32 torque, positions in float revolutions: as the builtin drive
    assert mine.rms_tracking_error == pytest.approx(builtin.rms_tracking_error, rel=1e-3)
    # its reply answers the frame before the command takes effect: one sample later than the builtin's
    assert mine.theta1_hat == pytest.approx(builtin.theta1_hat, rel=0.01)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_tune_replays_a_logged_moteus_run_to_its_own_estimates(tmp_path: Path, suffix: str) -> None:
    log = tmp_path / f"moteus{suffix}"
    summary = run(1.5, log=log)
    frames = list(can.LogReader(str(log)))
    assert all(m.is_fd and m.bitrate_switch for m in frames if not m.is_error_frame)  # FD and BRS kept
    assert {m.is_extended_id for m in frames} == {True, False}  # 29-bit commands, 11-bit replies
    report = tune(log, None, None, None, None, progress=False)
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0
    assert (online["theta1_hat"], online["theta2_hat"]) == (summary.theta1_hat, summary.theta2_hat)


def test_a_moteus_fault_stops_the_run_by_its_name() -> None:
    summary = run(1.0, {"faults": {"start_s": 0.3, "drive_fault": True}})
    assert summary.error == "the drive reports a fault: fault 33 (motor driver fault)"
    assert summary.zero_torque.startswith("zero torque delivered and acknowledged")


def test_a_repeated_reply_is_refused_and_lost_ones_are_polled_for() -> None:
    repeated = run(1.0, {"faults": {"seed": 1, "start_s": 0.2, "duplicate_rate": 0.05}})
    assert repeated.error is None and repeated.repeated_frames > 10 and repeated.samples_lost == 0
    lost = run(
        1.0, {"faults": {"seed": 2, "start_s": 0.2, "drop_rate": 0.03}}, clock="local", feedback_wait_s=None
    )
    assert lost.error is None and 5 < lost.samples_lost < 100
    assert lost.torque_inferred_samples == lost.samples_lost


def test_a_classic_bus_for_an_fd_profile_is_one_line_and_exit_2(tmp_path: Path) -> None:
    config = tmp_path / "moteus.yaml"
    config.write_text("profile: moteus\nnode_id: 1\nduration_s: 0.1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "drive", "run", "--config", str(config), "-i", "emulator", "-c", "default"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "profile moteus speaks CAN FD" in lines[0] and "is classic CAN" in lines[0]


@pytest.mark.parametrize("suffix", [".csv", ".trc"])
def test_a_log_format_that_drops_fd_frames_is_refused_before_the_run(tmp_path: Path, suffix: str) -> None:
    from drive.errors import ConfigError

    with pytest.raises(ConfigError, match=f"a \\{suffix} log drops CAN FD frames or their flags"):
        run(0.1, log=tmp_path / f"moteus{suffix}")
    assert not (tmp_path / f"moteus{suffix}").exists()


def test_the_drives_own_speed_is_logged_and_shown_beside_the_estimate(tmp_path: Path) -> None:
    log = tmp_path / "moteus.blf"
    run(1.0, log=log)
    series = api.read_log(log)
    assert series.drive_index.size == series.index.size
    # the emulator starts at 0.5 rad/s; one sample at no torque passes as it enters position mode
    assert series.drive_speed[0] == pytest.approx(0.5, abs=0.01)
    view, said = monitor_view(MOTEUS, log)
    assert "speed" in said and "voltage 24 V" in said and "temperature 30 deg C" in said
    assert view.refused == 0 and view.state == "Disabled"


def test_a_moteus_that_stops_by_itself_stops_the_run() -> None:
    summary = run(1.0, {"faults": {"start_s": 0.5, "drive_disable": True}})
    assert summary.error == "the drive left Enabled during the run: it reports Disabled (mode 0 (stopped))"
    assert 500 <= summary.ticks <= 502


def test_a_moteus_in_timeout_is_a_fault_that_says_so() -> None:
    """The emulated drive's watchdog expiry is mode 11, and the profile names it."""
    from drive.protocol.profiles.moteus import MoteusProfile
    from drive.protocol.states import DriveState, FaultCode
    from emulator.drives.moteus import MoteusSide

    profile = MoteusProfile(1)
    side = MoteusSide(1, 1e-4)
    arb, data = profile.startup()[0]
    side.status(DriveState.FAULT, FaultCode.WATCHDOG, 0.0, 0)
    side.action(can.Message(arbitration_id=arb & 0x1FFFFFFF, is_extended_id=True, is_fd=True, data=data), 0)
    key, reply = side.feedback(0, 0.0, 0.0, 0, 15)
    event = profile.handle(
        can.Message(arbitration_id=key & 0x7FF, is_extended_id=False, is_fd=True, data=reply)
    )
    assert event is not None and event.state is not None
    assert event.state.state == "Fault" and event.state.fault.startswith("timeout (mode 11)")


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_the_traffic_log_keeps_an_fd_frames_brs_and_esi(tmp_path: Path, suffix: str) -> None:
    """ESI is the sender's error-passive flag: no emulated drive sets it, so a frame is
    written through the loop's own traffic log here and read back."""
    from drive.runtime.traffic_log import TrafficLog

    log = TrafficLog(tmp_path / f"esi{suffix}", fd=True)
    flags = [(True, True), (True, False), (False, True)]
    for brs, esi in flags:
        log(
            can.Message(
                arbitration_id=0x100,
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=brs,
                error_state_indicator=esi,
                data=bytes(range(24)),
                timestamp=1.0,
            )
        )
    log.close()
    back = list(can.LogReader(str(tmp_path / f"esi{suffix}")))
    assert [(m.bitrate_switch, m.error_state_indicator) for m in back] == flags
    assert all(m.is_fd and bytes(m.data) == bytes(range(24)) for m in back)


def reply_frame(profile: Any, side: Any, frame: tuple[int, bytes], obey: bool = True) -> Any:
    """``frame`` taken by the emulated side (the state it asks for told back to it, where
    it ``obey``s), and its reply handled by ``profile``."""
    from drive.base.canid import EXTENDED
    from drive.protocol.states import DriveState, FaultCode

    arb, data = frame
    msg = can.Message(arbitration_id=arb & 0x1FFFFFFF, is_extended_id=True, is_fd=True, data=data)
    action = side.action(msg, 0)
    if obey and action is not None and action.what in ("Enable", "Disable"):
        state = DriveState.ENABLED if action.what == "Enable" else DriveState.DISABLED
        side.status(state, FaultCode.NONE, 0.0, 0)
    key, reply = side.feedback(0, 0.0, 0.0, 0, 15)
    extended = bool(key & EXTENDED)
    answer = can.Message(arbitration_id=key & 0x1FFFFFFF, is_extended_id=extended, is_fd=True, data=reply)
    return profile.handle(answer)


def test_the_start_up_goes_on_through_stopped_and_preparing_and_a_stop_is_confirmed_by_a_query() -> None:
    from drive.protocol.profiles.moteus import MoteusProfile
    from emulator.drives.moteus import MoteusSide

    profile, side = MoteusProfile(1), MoteusSide(1, 1e-4)
    said = []
    frames = profile.startup()
    for _ in range(5):
        event = reply_frame(profile, side, frames[0])
        said.append(
            event.state.detail if event.state is not None and event.state.detail else str(event.state)
        )
        frames = profile.outbox()
        if not frames:
            break
    assert said[:4] == ["mode 0 (stopped)", "mode 2 (preparing)", "mode 3 (preparing)", "mode 4 (preparing)"]
    assert event.state is not None and event.state.state == "Enabled" and not frames
    # the stop's reply says the mode it was parsed in: no state yet, a query follows
    stop = profile.shutdown()
    reply_frame(profile, side, stop[0])
    event = reply_frame(profile, side, stop[1])
    assert event.state is None
    query = profile.outbox()
    assert (
        len(query) == 1
        and profile.kind(
            can.Message(
                arbitration_id=query[0][0] & 0x1FFFFFFF, is_extended_id=True, is_fd=True, data=query[0][1]
            )
        )
        == "poll"
    )
    assert reply_frame(profile, side, query[0]).state.state == "Disabled"


def test_a_stop_the_drive_does_not_take_is_told_from_its_own_reply() -> None:
    """After the stop's reply (still position mode), the query's reply still says position
    mode: the stop was not taken, and the state says so."""
    from drive.protocol.profiles.moteus import MoteusProfile
    from emulator.drives.moteus import MoteusSide

    profile, side = MoteusProfile(1), MoteusSide(1, 1e-4)
    frames = profile.startup()
    while frames:
        reply_frame(profile, side, frames[0])
        frames = profile.outbox()
    stop = profile.shutdown()
    reply_frame(profile, side, stop[0])
    assert reply_frame(profile, side, stop[1], obey=False).state is None  # a stop it does not take
    assert reply_frame(profile, side, profile.outbox()[0]).state.state == "Enabled"


@pytest.mark.parametrize(
    ("limit", "code", "name"),
    [
        ({"position_max": 0.02}, 103, "servopos.position_min or servopos.position_max"),
        ({"max_velocity": 0.1}, 96, "servo.max_velocity"),
    ],
)
def test_a_torque_cut_by_the_drives_limit_stops_the_run_by_its_name_or_is_counted(
    limit: dict[str, float], code: int, name: str
) -> None:
    stopped = run(2.0, {"moteus": limit})
    assert stopped.error is not None and stopped.ticks < 2000
    assert stopped.error.startswith(f"the drive reports a fault: torque limited by {name} (code {code})")
    counted = run(2.0, {"moteus": limit}, moteus={"limits": "count"})
    assert counted.ticks == 2000 and counted.error is None
    assert any(f"torque limited by {name} (code {code}) in" in n for n in counted.notes)


def test_the_bus_load_is_the_frames_mjbots_package_builds_as_the_wire_carries_them() -> None:
    """The estimate (a 32-byte command on a 29-bit id, a 24-byte reply, CAN FD with BRS)
    against the in-process bus's account of the frames the run put on its wire."""
    from drive.protocol import busload
    from drive.settings.controller import DriveSettings
    from drive.settings.schema import from_mapping

    bus = can.Bus(**FD_BUS, mode="lockstep", profile="moteus", node_id=1, torque_limit=10.0)
    try:
        with api.Loop(bus, LOCKSTEP) as loop:
            loop.run(seconds=1.0)
        wire = bus.wire  # type: ignore[attr-defined]
        carried = wire.busy / 1.0  # s of the wire a second
    finally:
        bus.shutdown()
    profile = from_mapping(DriveSettings, MOTEUS, "m.yaml").make_profile(1)
    frames = profile.frames_per_tick(0)
    assert [(f.length, f.extended, f.fd, f.brs) for f in frames] == [
        (32, True, True, True),
        (24, False, True, True),
    ]
    estimate = busload.load(frames, 1000.0, 1, 1e6, 5e6)
    assert carried == pytest.approx(estimate, rel=0.03)
    # without BRS, at the nominal rate all through: about 2.7 times two classic frames
    slow = busload.load(frames, 1000.0, 1, 1e6)
    assert slow / busload.load([(8, 1.0), (8, 1.0)], 1000.0, 1, 1e6) == pytest.approx(2.7, abs=0.2)


def test_a_prefix_on_both_sides_runs_and_every_frame_carries_it(tmp_path: Path) -> None:
    log = tmp_path / "prefix.blf"
    summary = run(0.5, {"moteus": {"prefix": 5}}, log=log, moteus={"prefix": 5})
    assert summary.error is None and summary.ticks == 500
    ids = {m.arbitration_id >> 16 for m in can.LogReader(str(log)) if not m.is_error_frame}
    assert ids == {5}
    # a prefix the drive does not have: no frame of the controller's is its
    with pytest.raises(Exception, match="did not report Enabled"):
        run(0.2, {"moteus": {"prefix": 4}}, moteus={"prefix": 5}, enable_timeout_s=0.2)


def test_node_id_127_is_the_broadcast_address_and_refused() -> None:
    from drive.errors import ConfigError
    from drive.settings.controller import DriveSettings
    from drive.settings.schema import from_mapping

    with pytest.raises(ConfigError, match="node_id: expected a number from 1 to 126 for profile moteus"):
        from_mapping(DriveSettings, {**MOTEUS, "node_id": 127}, "m.yaml")


def test_a_fault_from_before_is_cleared_by_a_stop_and_the_run_starts() -> None:
    """The stop and the start-up go out back to back: the stop's reply (fault, as parsed) is
    placed at its own frame, the start-up's after it.  Without clear_faults the run does not
    start; its safe stop, a stop, clears the fault all the same (moteus clears on a stop)."""

    def disabled(node: Any) -> None:
        assert node.state == "Disabled"

    fault_from_before(
        lambda: can.Bus(**FD_BUS, mode="lockstep", profile="moteus", node_id=1, torque_limit=10.0),
        LOCKSTEP,
        "in fault from before this run",
        disabled,
    )
