"""Every injected fault against the loop in lockstep, and what the controller did.

    python -m scripts.fault_campaign [--duration S] [--json]

The emulator node runs in a thread on python-can's in-process virtual bus with one fault
configured (seeded), the controller against it; a third bus listens to everything.  Per
fault: whether the controller detected it (a safe stop, or frames refused and counted),
how many ticks after the injection it reached zero torque, and how many of the frames on
the bus are missing from the controller's traffic log.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from drive.settings.emulator import EmulatorSettings
from drive.settings.faults import FaultSettings
from emulator.drives.node import DriveNode
from scripts._args import parse

START_S = 0.5
CODEC = Codec()


class Intruder:
    """A third node on the bus: watches the traffic and sends what ``act`` decides."""

    def __init__(self, bus: can.BusABC, act: Callable[[can.Message, Intruder], list[can.Message]]) -> None:
        self.bus = bus
        self.act = act
        self.sent: list[tuple[int, can.Message]] = []  # (drive sample, frame)
        self.sample = 0
        self.counter: int | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is None:
                continue
            try:
                if msg.arbitration_id == CODEC.feedback.frame_id:
                    self.sample = CODEC.feedback.decode(msg.data).sample
                elif msg.arbitration_id == CODEC.command.frame_id:
                    self.counter = CODEC.command.decode(msg.data).counter
            except ValueError:
                continue  # someone else's garbage
            for frame in self.act(msg, self):
                self.bus.send(frame)
                self.sent.append((self.sample, frame))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


def frame(arb: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def second_sender(msg: can.Message, me: Intruder) -> list[can.Message]:
    """From 1 s on, 80 N m with a valid CRC, a counter three ahead and the current sample."""
    if msg.arbitration_id != CODEC.command.frame_id or me.sample < 1000 or me.counter is None:
        return []
    return [frame(CODEC.command.frame_id, CODEC.command.encode((80.0, me.counter + 3, me.sample)))]


_RNG = random.Random(7)
PROTECTED = (CODEC.command.frame_id, CODEC.feedback.frame_id, CODEC.status.frame_id, CODEC.control.frame_id)


def random_flood(msg: can.Message, me: Intruder) -> list[can.Message]:
    """From 1 s on, a random frame on every protected id for each frame seen."""
    if me.sample < 1000 or msg.arbitration_id != CODEC.feedback.frame_id:
        return []
    return [
        frame(arb, bytes(_RNG.getrandbits(8) for _ in range(3 if arb == CODEC.control.frame_id else 8)))
        for arb in PROTECTED
    ]


def third_disable(msg: can.Message, me: Intruder) -> list[can.Message]:
    """At sample 1000, a valid Disable request."""
    if msg.arbitration_id == CODEC.feedback.frame_id and me.sample >= 1000 and not me.sent:
        return [frame(CODEC.control.frame_id, CODEC.control.encode(("Disable", 9)))]
    return []


INTRUDERS = {"second sender": second_sender, "flood": random_flood, "disable": third_disable}

SCENARIOS: dict[str, dict[str, Any]] = {
    "none": {},
    "bad CRC (5 % of feedback)": {"corrupt_rate": 0.05},
    "stale counter (5 %)": {"stale_rate": 0.05},
    "duplicated (5 %)": {"duplicate_rate": 0.05},
    "dropped (2 %)": {"drop_rate": 0.02},
    "reordered (2 %)": {"reorder_rate": 0.02},
    "delayed 3 samples": {"delay_samples": 3},
    "bus silence 0.5 s": {"silence_s": 0.5},
    "encoder glitch 20000 counts": {"glitch_counts": 20000},
    "drive fault": {"drive_fault": True},
    "drive disables itself, no error": {"drive_disable": True},
    "torque saturation at 2 N m": {"emulator": {"torque_limit": 2.0}},
    "second sender, valid E2E (1 s)": {"intruder": "second sender"},
    "random flood on the protected ids (1 s)": {"intruder": "flood"},
    "Disable from a third client (1 s)": {"intruder": "disable"},
}


def run_scenario(name: str, duration: float, workdir: Path, channel: str) -> dict[str, Any]:
    spec = dict(SCENARIOS[name])
    emulator_overrides = spec.pop("emulator", {})
    act = INTRUDERS.get(spec.pop("intruder", ""))
    faults = FaultSettings(seed=1, start_s=START_S, **spec)
    settings = replace(EmulatorSettings(mode="lockstep", faults=faults), **emulator_overrides)
    codec = Codec()
    node_bus = can.Bus(interface="virtual", channel=channel)
    sniffer = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(settings, node_bus, codec)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    intruder = None if act is None else Intruder(can.Bus(interface="virtual", channel=channel), act)
    log = workdir / f"{channel}.blf"
    try:
        summary = run_controller(
            None,
            {"duration_s": duration, "feedback_timeout_ticks": 50, "log": {"file": str(log)}},
            {"interface": "virtual", "channel": channel},
            threading.Event(),
        )
    finally:
        node.stop.set()
        thread.join(timeout=5)
        node_bus.shutdown()
        if intruder is not None:
            intruder.close()
            intruder.bus.shutdown()
    on_bus = 0
    while sniffer.recv(0.0) is not None:
        on_bus += 1
    sniffer.shutdown()
    first = None if node.faults is None else node.faults.first_step
    if intruder is not None:
        first = intruder.sent[0][0] if intruder.sent else None
    stopped = summary.error is not None
    counted = (
        summary.invalid_frames + summary.repeated_frames + summary.samples_lost + summary.saturation_reports
    )
    heard = summary.drive_sample
    to_safe = heard - first if stopped and first is not None and heard is not None else None
    return {
        "fault": name,
        "detected": stopped or counted > 0,
        "outcome": "safe stop" if stopped else "ran to the end",
        "samples_to_safe_state": to_safe,
        "frames_refused_or_missed": counted,
        "frames_lost_from_log": on_bus - (summary.log_frames or 0),
        "final_drive_state": node.state,
        "last_applied_torque": node.applied,
        "reason": summary.error or summary.saturation or "",
        "injected": (0 if node.faults is None else node.faults.injected)
        + (0 if intruder is None else len(intruder.sent)),
        "theta1_hat": summary.theta1_hat,
        "theta2_hat": summary.theta2_hat,
    }


def campaign(duration: float) -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as tmp:
        return [run_scenario(name, duration, Path(tmp), f"campaign-{i}") for i, name in enumerate(SCENARIOS)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=2.0, help="seconds of each run (default 2)")
    parser.add_argument("--json", action="store_true")
    args = parse(parser, argv, duration=1.0)
    rows = campaign(args.duration)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"faults injected from t = {START_S:g} s (tick {round(START_S * 1000)}), lockstep, 1 kHz, LuGre")
    print(
        "| fault | detected | outcome | samples to safe state | refused or missed "
        "| lost from log | drive | reason |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        ticks = "-" if r["samples_to_safe_state"] is None else str(r["samples_to_safe_state"])
        print(
            f"| {r['fault']} | {'yes' if r['detected'] else 'no'} | {r['outcome']} | {ticks} "
            f"| {r['frames_refused_or_missed']} | {r['frames_lost_from_log']} | {r['final_drive_state']} "
            f"| {r['reason']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
