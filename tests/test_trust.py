"""The loop trusts nothing on the bus: drive time under losses and stalls, exact replay,
a second sender, a random flood, a drive that stops obeying."""

from __future__ import annotations

import os
import random
import re
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from drive.settings.controller import load_settings
from drive.settings.emulator import EmulatorSettings
from drive.settings.faults import FaultSettings
from drive.tuning.tune import tune
from emulator.drives.node import DriveNode
from emulator.offline.simulate import Scenario, simulate
from scripts.fault_campaign import Intruder, frame, second_sender
from tests.conftest import EMULATED_MOTOR, run_against_nodes, wait_for_log

CODEC = Codec()
DROPS = FaultSettings(seed=3, start_s=0.5, drop_rate=0.02)


def lockstep(
    make_bus: Callable[[str], can.BusABC],
    channel: str,
    faults: FaultSettings,
    duration: float,
    applied: list[float] | None = None,
    **overrides: Any,
) -> tuple[dict[str, Any], DriveNode]:
    """``applied``: filled with the torque the drive applied over each sample."""

    def use_plant(nodes: list[DriveNode]) -> None:
        if applied is not None:
            nodes[0].on_sample = lambda node: applied.append(node.applied)

    summary, nodes = run_against_nodes(
        make_bus,
        channel,
        [EmulatorSettings(mode="lockstep", faults=faults)],
        {"duration_s": duration, "controller": {"k1": 3.0}, **overrides},
        prepare=use_plant,
    )
    return summary, nodes[0]


def test_lossy_lockstep_equals_the_offline_loop_with_the_same_losses(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    duration = 10.0
    summary, node = lockstep(virtual_buses, "trust-drops", DROPS, duration)
    assert summary.error is None
    lost = summary.samples_lost
    assert lost == node.faults.injected > 100  # type: ignore[union-attr]
    assert summary.last_sample == round(duration * 1000) - 1 + lost
    settings = load_settings(None, {"controller": {"k1": 3.0}})
    emu = EmulatorSettings()
    offline = simulate(
        Scenario(
            plant="lugre",
            duration=duration + 0.5,
            controller=settings.controller_config(CODEC.torque_resolution),
            encoder_bits=settings.encoder_bits,
            x1_0=emu.initial_position,
            x2_0=emu.initial_velocity,
            faults=DROPS,
        )
    ).series
    at = summary.last_sample
    assert offline["delivered"][: at + 1].sum() == round(duration * 1000)  # the same samples lost
    assert summary.theta1_hat == pytest.approx(offline["theta1_hat"][at], abs=1e-9)
    assert summary.theta2_hat == pytest.approx(offline["theta2_hat"][at], abs=1e-9)
    clean, _ = lockstep(virtual_buses, "trust-clean", FaultSettings(), duration)
    for key in ("theta1_hat", "theta2_hat"):
        assert getattr(summary, key) == pytest.approx(getattr(clean, key), rel=0.02), key


def test_realtime_run_with_losses_and_a_stall_replays_exactly(
    emulator_process: Callable[..., Any], tmp_path: Path, virtual_buses: Callable[[str], can.BusABC]
) -> None:
    duration = 10.0
    emu, url = emulator_process(
        mode="realtime",
        watchdog_ms=1000.0,  # the stall must not fault the drive: this run goes on
        faults={"seed": 3, "start_s": 0.5, "drop_rate": 0.02},
    )
    log = tmp_path / "traffic.blf"
    config = tmp_path / "controller.yaml"
    settings = {
        "duration_s": duration,
        "controller": {"k1": 3.0, **EMULATED_MOTOR},
        "feedback_timeout_ticks": 400,  # 0.4 s: longer than the stall
        "log": {"file": str(log)},
    }
    import yaml

    config.write_text(yaml.safe_dump(settings))

    def stall() -> None:
        time.sleep(2.0)  # the fault's schedule, not a wait for a result
        os.kill(emu.proc.pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(emu.proc.pid, signal.SIGCONT)

    staller = threading.Thread(target=stall, daemon=True)
    staller.start()
    summary = run_controller(str(config), {}, {"interface": "socketcand", "channel": url}, threading.Event())
    staller.join()
    report = emu.stop()
    assert summary.error is None, summary.error
    assert summary.samples_lost > 50  # the drops
    assert report["max_applied_age"] < 2  # the drive never applied an answer older than the last sample
    replayed = tune(log, None, str(config), [3.0], None, progress=False)
    assert replayed["candidates"][0]["telemetry_max_rel_error"] < 1e-5
    # the replay above is the exact check; this one only says the estimates head where a
    # clean run's do: in real time the trajectory is not lockstep's (commands that came late
    # held by the drive, the stall), and theta1 after 10 s has come out 5 to 8 % from the
    # clean lockstep run's on this machine, run to run (CI once at 5.4 %, an idle run at 7.4 %,
    # a slow CI host at 15.2 %)
    clean, _ = lockstep(virtual_buses, "trust-rt-clean", FaultSettings(), duration)
    for key in ("theta1_hat", "theta2_hat"):
        assert getattr(summary, key) == pytest.approx(getattr(clean, key), rel=0.25), key


def test_a_second_sender_with_valid_e2e_is_stopped_within_20_ms(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    # valid CRC, a counter three ahead of the genuine one, answering the current sample
    intruder = Intruder(virtual_buses("trust-foreign"), second_sender)
    applied: list[float] = []
    try:
        summary, node = lockstep(virtual_buses, "trust-foreign", FaultSettings(), 3.0, applied)
    finally:
        intruder.close()
    assert intruder.sent, "the intruder never sent"
    first = intruder.sent[0][0]
    assert summary.error is not None  # the run was stopped
    stopped_at = summary.drive_sample
    assert stopped_at - first <= 20, (summary.error, node.fault)
    foreign_samples = sum(abs(t) > 50.0 for t in applied)  # ours stay below 10 N m here
    assert foreign_samples <= 20
    assert node.fault == "SecondSender" or "another sender" in summary.error
    # the intruder goes on during the safe stop: its frames are logged, the stop still waits
    assert "not delivered" not in summary.stop_reason


def test_a_random_flood_on_every_protected_id_applies_nothing(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path
) -> None:
    rng = random.Random(7)
    ids = (CODEC.command.frame_id, CODEC.feedback.frame_id, CODEC.status.frame_id, CODEC.control.frame_id)
    flood_bus = virtual_buses("trust-flood")
    done = threading.Event()
    sent = [0]

    def flood() -> None:
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < 2.0 and not done.is_set():
            for arb in ids:
                length = 3 if arb == CODEC.control.frame_id else 8
                flood_bus.send(frame(arb, bytes(rng.getrandbits(8) for _ in range(length))))
                sent[0] += 1
            k += 1
            # 2,500 rounds a second, 10,000 frames: paced by the flood's own clock
            while time.monotonic() - start < k / 2500 and not done.is_set():
                time.sleep(0.0002)

    applied: list[float] = []
    flooder = threading.Thread(target=flood, daemon=True)
    log = tmp_path / "flood.blf"
    flooder.start()
    try:
        summary, _ = lockstep(
            virtual_buses, "trust-flood", FaultSettings(), 3.0, applied, log={"file": str(log)}
        )
    finally:
        done.set()
        flooder.join(timeout=5)
    assert sent[0] > 100
    assert summary.error is not None  # the feedback's or the drive's E2E window went invalid
    ours = {
        CODEC.command.decode(m.data).torque
        for m in can.LogReader(str(log))
        if not m.is_rx and m.arbitration_id == CODEC.command.frame_id
    }
    assert all(t == 0.0 or t in ours for t in applied)  # nothing but our commands applied


def test_disable_from_a_third_client_stops_the_run(virtual_buses: Callable[[str], can.BusABC]) -> None:
    def disable(msg: can.Message, me: Intruder) -> list[can.Message]:
        if msg.arbitration_id == CODEC.feedback.frame_id and me.sample == 500 and not me.sent:
            return [frame(CODEC.control.frame_id, CODEC.control.encode(("Disable", 9)))]
        return []

    intruder = Intruder(virtual_buses("trust-disable"), disable)
    try:
        summary, node = lockstep(virtual_buses, "trust-disable", FaultSettings(), 3.0)
    finally:
        intruder.close()
    assert intruder.sent
    # DriveControl is the controller's id: the Disable is another sender's, seen in its frame
    assert summary.error.startswith("DriveControl (0x120) came from the bus, and this controller sends")
    # the intruder is a thread reading the bus behind the lockstep loop: it sends once it got
    # to sample 500's frame (CI's compiled build: 33 samples later), and the loop stops then
    assert 500 <= summary.drive_sample < 600  # on the Disable, long before the run's 3,000
    assert "not delivered" not in summary.stop_reason  # the stop went out, its answers logged
    assert node.state == "Disabled" and node.applied == 0.0


def test_a_stalled_controller_answers_only_fresh_samples_and_replays_exactly(
    emulator_process: Callable[..., Any], tmp_path: Path
) -> None:
    import json
    import subprocess
    import sys

    import yaml

    emu, url = emulator_process(mode="realtime", watchdog_ms=1000.0)
    log = tmp_path / "traffic.blf"
    config = tmp_path / "controller.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "duration_s": 4.0,
                "controller": {"k1": 3.0, **EMULATED_MOTOR},
                "feedback_timeout_ticks": 400,
                "bus": {"interface": "socketcand", "channel": url},
                "log": {"file": str(log)},
            }
        )
    )
    ctrl = subprocess.Popen(
        [sys.executable, "-m", "drive", "run", "--config", str(config), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_log(log, 30_000)
    ctrl.send_signal(signal.SIGSTOP)
    time.sleep(0.2)  # the stall itself
    ctrl.send_signal(signal.SIGCONT)
    out, err = ctrl.communicate(timeout=60)
    report = emu.stop()
    assert ctrl.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert report["max_applied_age"] < 2  # nothing stale was applied after the stall
    replayed = tune(log, None, str(config), [3.0], None, progress=False)
    assert replayed["unanswered_samples"] > 100  # the positions queued in the stall: observed, not answered
    assert replayed["samples"] == summary["ticks"] + replayed["unanswered_samples"]
    assert replayed["candidates"][0]["telemetry_max_rel_error"] < 1e-5


@pytest.mark.parametrize(
    ("profile", "said", "within"),
    [
        ({}, "it reports Disabled", 10),  # the status comes every 10 samples
        ({"profile": "odrive", "firmware": "0.5.6"}, "it reports Disabled (axis state IDLE)", 10),
        ({"profile": "odrive", "firmware": "0.6"}, "it reports Disabled (axis state IDLE)", 10),
        (
            {"profile": "cia402", "node_id": 1},
            "it reports Disabled (statusword 0x0240 (SWITCH_ON_DISABLED))",
            1,
        ),
    ],
    ids=["builtin", "odrive-0.5.6", "odrive-0.6", "cia402"],
)
def test_a_drive_that_disables_itself_stops_the_run(
    virtual_buses: Callable[[str], can.BusABC], profile: dict[str, Any], said: str, within: int
) -> None:
    """No error, no fault: the drive just stops obeying (a brown-out of its power stage)."""
    emulated = {k: v for k, v in profile.items() if k in ("profile", "firmware", "node_id")}
    faults = FaultSettings(start_s=0.5, drive_disable=True)
    channel = f"disable-{'-'.join(map(str, profile.values())) or 'builtin'}"
    summary, (node,) = run_against_nodes(
        virtual_buses,
        channel,
        [EmulatorSettings(mode="lockstep", faults=faults, **emulated)],
        {**profile, "duration_s": 2.0, "controller": {"torque_limit": 10.0}},
    )
    assert summary.error == f"the drive left Enabled during the run: {said}"
    assert 500 <= summary.ticks <= 500 + within + 1
    assert node.state == "Disabled"


class BehindTheDrive(can.BusABC):
    """The drive node's bus with a third sender right behind it: after each feedback the
    drive sends while Enabled, ``act`` (the genuine frame's fields, this sender) decides
    what follows it on the wire, at once.  The forged frames are scheduled by the drive's
    samples, not by a thread that watches the bus and may come late on a loaded machine
    (pinned to one busy core, that one came after the next genuine frame in 6 of 8 runs)."""

    def __init__(self, node: DriveNode, act: Callable[[Any, BehindTheDrive], list[can.Message]]) -> None:
        self.inner = node.bus
        self.node = node
        self.act = act
        self.enabled = 0  # feedback frames the drive sent while enabled, this one included
        self.sent: list[tuple[int, can.Message]] = []  # (the genuine frame's sample, a forged frame)
        super().__init__(channel="behind the drive")
        node.bus = self

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        if msg.arbitration_id != CODEC.feedback.frame_id or self.node.state != "Enabled":
            return
        self.enabled += 1
        fb = CODEC.feedback.decode(msg.data)
        for forged in self.act(fb, self):
            self.inner.send(forged)
            self.sent.append((fb.sample, forged))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:  # the inner bus is the fixture's to shut down
        super().shutdown()


def run_behind_the_drive(
    virtual_buses: Callable[[str], can.BusABC],
    channel: str,
    act: Callable[[Any, BehindTheDrive], list[can.Message]],
) -> tuple[Any, DriveNode, BehindTheDrive]:
    """A 2 s real-time run of the built-in drive with ``act`` sending behind it."""
    forgers: list[BehindTheDrive] = []
    summary, nodes = run_against_nodes(
        virtual_buses,
        channel,
        [EmulatorSettings(mode="realtime")],
        {"duration_s": 2.0, "controller": {"k1": 3.0}, "feedback_wait_s": None},
        prepare=lambda nodes: forgers.append(BehindTheDrive(nodes[0], act)),
    )
    forgers[0].shutdown()
    return summary, nodes[0], forgers[0]


def test_forged_feedback_interleaved_with_the_drives_stops_at_the_next_genuine_frame(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """A third node that, from 300 samples after enable, follows every 8th genuine
    EncoderFeedback with one of its own: the counter and the sample two ahead, a valid CRC,
    the position moved by 546 counts and no applied command reported, skipping the samples
    a DriveStatus cross-checks.  The controller takes at most that first forged frame, and
    stops at the next genuine one, naming the stream.  In real time: in lockstep the drive
    would wait for an answer to the sample the forged frame hid, and never send the next
    genuine one."""
    from scripts.fault_campaign import frame

    def forge(fb: Any, me: BehindTheDrive) -> list[can.Message]:
        if me.enabled < 300 or me.enabled % 8 or (fb.sample + 2) % 10 == 0:
            return []
        counter, sample = (fb.counter + 2) & 0xF, (fb.sample + 2) & 0xFFFF
        return [
            frame(CODEC.feedback.frame_id, CODEC.feedback.encode((fb.position + 546, counter, sample, 15)))
        ]

    summary, node, forger = run_behind_the_drive(virtual_buses, "trust-forged", forge)
    assert forger.sent, "nothing was forged"
    first = forger.sent[0][0] + 2  # the sample the first forged frame claimed
    assert summary.last_sample <= first  # nothing observed after it: the next genuine frame stopped it
    assert re.fullmatch(
        r"EncoderFeedback \(0x102\): counter \d+ after \d+, which jumped 2: a skipped one came back: "
        r"two senders on the drive's stream \(a forged or replayed frame\)",
        summary.error,
    ), summary.error
    assert len(forger.sent) == 1  # stopped before a second one
    assert node.state == "Disabled" and node.applied == 0.0


def test_a_forged_sample_jump_is_named_and_the_summary_keeps_the_last_trusted_sample(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """One frame right behind a genuine one, 800 samples after enable (past the 0.2 s of
    positions timed against the wall clock, after which bus time may witness a gap), with
    the next counter, a valid CRC and the sample 1000 ahead: not a drive silent for a
    second (the bus saw no second pass), and the summary's drive sample is the last one the
    controller trusted, not the forged."""
    from scripts.fault_campaign import frame

    def forge(fb: Any, me: BehindTheDrive) -> list[can.Message]:
        if me.enabled != 800:
            return []
        counter, sample = (fb.counter + 1) & 0xF, (fb.sample + 1000) & 0xFFFF
        return [frame(CODEC.feedback.frame_id, CODEC.feedback.encode((fb.position, counter, sample, 15)))]

    summary, node, forger = run_behind_the_drive(virtual_buses, "trust-jump", forge)
    genuine = forger.sent[0][0]  # the sample of the genuine frame the forged one followed
    assert re.fullmatch(
        r"a position 1000 drive samples \(1000 ms\) after the last position came \d+\.\d ms after it: "
        r"a sample count that jumped, not the drive's clock; another sender's or a corrupt frame",
        summary.error,
    ), summary.error
    assert genuine <= summary.drive_sample <= genuine + 2
    assert node.state == "Disabled" and node.applied == 0.0


@pytest.mark.parametrize(
    ("drive", "clock", "faults"),
    [
        (
            {"mode": "realtime", "profile": "odrive", "firmware": "0.6", "node_id": 3},
            "drive",
            {"start_s": 0.0, "applied_lag_statuses": 3},
        ),
        (
            {"mode": "lockstep", "profile": "cia402", "node_id": 1, "rated_torque": 1.0},
            "local",
            {"start_s": 0.3, "delay_samples": 30},
        ),
    ],
    ids=["odrive-0.6", "cia402"],
)
def test_a_late_report_of_the_applied_torque_is_not_another_senders(
    virtual_buses: Callable[[str], can.BusABC],
    drive: dict[str, Any],
    clock: str,
    faults: dict[str, Any],
) -> None:
    """Reports of the applied torque that do not say which command they are about
    (ODrive's Get_Torques, CiA 402's 0x6077), about one sent up to 30 ticks before the
    newest: a 0.6 ODrive whose Get_Torques (every 10 samples) lags by 30 samples, as its
    example runs it; a
    CiA 402 drive, commanded on the controller's clock, each of whose frames goes out 30
    frames late from 0.3 s on (a loaded drive or gateway; or, the same to the loop, a host
    catching up a burst of ticks).  Ours, late: each run goes to its end."""
    summary, _ = run_against_nodes(
        virtual_buses,
        f"trust-late-{drive['profile']}",
        [EmulatorSettings(faults=FaultSettings(**faults), torque_limit=20.0, **drive)],
        {
            "profile": drive["profile"],
            "node_id": drive["node_id"],
            "clock": clock,
            "duration_s": 1.5,
            "feedback_wait_s": None,
            "controller": {"k1": 3.0, "torque_limit": 20.0},  # never saturated: each command differs
            # a report may be of any command of the feedback timeout's (3 by default), and
            # its pairing is that loose: the band wider too (0.1 rated by default), else a
            # loaded host's late ticks tip the window's mean past half of it (CI: +0.08 N m)
            **(
                {"cia402": {"torque_actual_among": 50, "torque_actual_band": 0.5}}
                if drive["profile"] == "cia402"
                else {}
            ),
        },
    )
    assert summary.error is None, summary.error
    assert summary.stop_reason == "duration reached"


# J1939-like traffic: engine and body PGNs, and 29-bit ids whose low 11 bits are ours
J1939_IDS = (0x0CF00400, 0x18FEF100, 0x18FECA20, 0x18FF0101, 0x18FEF102, 0x00000101, 0x00000102, 0x00000120)


def j1939_traffic(msg: can.Message, me: Intruder) -> list[can.Message]:
    """For each of the controller's commands, one or two 8-byte 29-bit frames: about 1.33
    frames a millisecond, 20 % of a 1 Mbit/s bus."""
    if msg.is_extended_id or msg.arbitration_id != CODEC.command.frame_id:
        return []
    n = 2 if len(me.sent) % 4 == 3 else 1
    k = len(me.sent)
    return [
        can.Message(
            arbitration_id=J1939_IDS[(k + i) % len(J1939_IDS)],
            is_extended_id=True,
            data=bytes((k + i + j) & 0xFF for j in range(8)),
        )
        for i in range(n)
    ]


def test_29_bit_traffic_whose_low_bits_are_ours_leaves_the_run_untouched(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path
) -> None:
    """An extended 0x00000101 latched the drive's SecondSender and an extended 0x00000102
    was read as encoder feedback: the extended flag is part of the id."""
    from drive.protocol.busload import frame_bits

    duration = 3.0
    log = tmp_path / "shared.blf"
    intruder = Intruder(virtual_buses("trust-j1939"), j1939_traffic)
    try:
        summary, node = lockstep(
            virtual_buses, "trust-j1939", FaultSettings(), duration, log={"file": str(log)}
        )
    finally:
        intruder.close()
    clean, _ = lockstep(virtual_buses, "trust-j1939-clean", FaultSettings(), duration)
    assert summary.error is None and summary.stop_reason == "duration reached", summary.stop_reason
    share = len(intruder.sent) * frame_bits(8, extended=True)[1] / (duration * 1e6)
    assert share > 0.2, share
    assert summary.extended_frames >= len(intruder.sent) * 0.95  # all but those of the stop
    assert node.fault == "None" and node.stats.invalid_commands == 0
    for key in ("theta1_hat", "theta2_hat", "rms_tracking_error", "last_sample"):
        assert getattr(summary, key) == getattr(clean, key), key  # bit for bit: never read
    read = tune(log, None, None, [3.0], None, progress=False)
    assert read["extended_frames"] == summary.extended_frames


def test_a_second_controller_hears_the_first_and_leaves_its_drive_alone(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """A controller started on a bus where another already commands the drive: it hears
    that master's commands before it sends anything, does not start, and sends nothing,
    so the first runs to its end undisturbed (had the second sent its enable request or a
    zero torque, the first would have stopped on a frame on its own ids)."""
    first: list[Any] = []
    started = threading.Event()

    def watch(nodes: list[DriveNode]) -> None:
        def stepped(
            node: DriveNode,
        ) -> None:  # the first controller is under way: its commands pace the drive
            if node.stats.steps == 200:
                started.set()

        nodes[0].on_sample = stepped

    running = threading.Thread(
        target=lambda: first.append(
            run_against_nodes(
                virtual_buses, "trust-two", [EmulatorSettings(mode="lockstep")], {"duration_s": 3.0}, watch
            )[0]
        )
    )
    running.start()
    assert started.wait(30), "the first controller never got going"
    second = run_controller(
        None,
        {"telemetry_every": 0, "duration_s": 1.0},
        {"interface": "virtual", "channel": "trust-two"},
        threading.Event(),
    )
    running.join(60)
    assert re.fullmatch(
        r"before it sent anything, TorqueCommand \(0x101\) came from the bus, and this controller sends that "
        r"id: another sender is on the bus \(.*\): the run did not start",
        second.error or "",
    ), second.error
    assert second.ticks == 0 and second.zero_torque.startswith("no zero torque sent"), second
    assert first[0].error is None and first[0].stop_reason == "duration reached", first[0].error
