"""Latency, jitter and speed of the controller loop over CAN, side by side in one run.

    python -m scripts.bench_loop [--realtime-seconds 20] [--recommended-seconds 60]
                                 [--lockstep-seconds 10] [--json FILE]
    python -m scripts.vcan_guest -- .venv/bin/python -m scripts.bench_loop --guest --lockstep-seconds 1

LuGre plant, chirp, 1 kHz, the built-in DBC:

1. the loop against an instant in-memory bus (no transport, no second process): the cost
   of the tick itself, decode + observer + control + encode, and receive-to-send; the old
   path (cantools encode and decode, ``cantools.autosar``'s CRC) and the new one
   (layouts compiled from the DBC, crcmod-plus), interleaved three times;
2. lockstep through the in-process emulator bus (``interface: emulator``);
3. lockstep on python-can's in-process ``virtual`` bus, the emulator node in a thread;
4. lockstep with the emulator in its own process, through its socketcand server on
   127.0.0.1, and through python-can-remote's server (the old one, kept in
   ``scripts/remote_emulator.py`` to be measured against), interleaved, the two processes
   pinned to one CPU, then on two;
5. real time at 1 kHz through the socketcand server, with each ``realtime:`` option alone for
   ``--realtime-seconds``, and the recommended set of them for ``--recommended-seconds``:
   overruns (a command out more than 1 ms after its feedback), stalls (a wake-up more than
   2 ms late: the host) and the overruns outside them, wake-up jitter, watchdog faults.

Percentiles over every tick of each run.  Absolute figures move with the load of this
shared machine: each run is preceded by the fixed calibration workload of
``bench_offline.py`` (150 000 small calls), whose time is printed beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import yaml
from cantools.autosar.end_to_end import compute_profile2_crc

from drive.calibration import calibration
from drive.core.controller import AdaptiveController
from drive.demo import Emulator
from drive.errors import FrameError
from drive.protocol.codec import Codec
from drive.protocol.message import MessageCodec, R
from drive.protocol.profiles.builtin import BuiltinProfile
from drive.runtime.app import run_controller, run_loop
from drive.runtime.axis import Axis
from drive.runtime.run import Run, make_loop
from drive.settings.controller import DriveSettings, load_settings
from drive.settings.emulator import EmulatorSettings
from emulator.drives.node import DriveNode
from scripts._args import parse

KEYS = (
    "ticks",
    "overruns",
    "stalls",
    "overruns_outside_stalls",
    "tick_compute_p50_us",
    "tick_compute_p99_us",
    "rx_to_tx_p50_us",
    "rx_to_tx_p99_us",
    "jitter_p50_us",
    "jitter_p99_us",
    "jitter_max_us",
)


# The old path of the codec, timed beside the package's: cantools' own Message for
# every role's frame (a dict of signal values each way) and cantools.autosar's CRC, as the
# package did before its layouts were compiled (tests/test_properties.py holds the two
# to the same bytes and records).


class CantoolsMessage(MessageCodec[R]):
    """A role's frame through cantools alone."""

    def encode(self, values: Sequence[Any]) -> bytes:
        if self._tables:
            values = self._to_values(values)
        full = {s.name: 0 for s in self.message.signals}
        full.update(zip(self.signals, values, strict=True))
        for sig in self.message.signals:  # cantools does not wrap a counter to its width
            if not sig.is_float and sig.scale == 1 and not sig.is_signed:
                full[sig.name] = int(full[sig.name]) & ((1 << sig.length) - 1)
        data = bytes(self.message.encode(full, strict=False))
        if self.data_id is None:
            return data
        crc = compute_profile2_crc(data, self.data_id)
        assert crc is not None  # None only for a frame shorter than 2 bytes
        return bytes((crc,)) + data[1:]

    def fields(self, data: bytes | bytearray) -> tuple[Any, ...]:
        if len(data) != self.length:
            raise FrameError(
                f"{self.name} (0x{self.frame_id:03X}): length {len(data)}, expected {self.length}"
            )
        if self.data_id is not None and compute_profile2_crc(bytes(data), self.data_id) != data[0]:
            raise FrameError(f"{self.name} (0x{self.frame_id:03X}): CRC mismatch")
        try:
            v = self.message.decode(bytes(data), decode_choices=False)
        except Exception as exc:
            raise FrameError(f"{self.name} (0x{self.frame_id:03X}): cannot decode: {exc}") from None
        values = tuple(v[name] for name in self.signals)
        return self._to_names(values) if self._tables else values


class CantoolsCodec(Codec):
    """The built-in drive's roles on the old path."""

    message_codec = CantoolsMessage


class InstantDrive(can.BusABC):
    """A bus that answers each command at once with the next feedback frame."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.k = 0
        self.queue: list[can.Message] = []
        super().__init__(channel="instant")

    def _frame(self, arbitration_id: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        c = self.codec
        if msg.arbitration_id == c.control.frame_id:
            command = c.control.decode(msg.data).command
            if command == "Enable":
                self.queue.append(
                    self._frame(c.status.frame_id, c.status.encode(("Enabled", "None", 0.0, 0, 0)))
                )
                self.queue.append(self._frame(c.feedback.frame_id, c.feedback.encode((0, 0, 0, 15))))
            elif command == "Disable":  # acknowledged, so the safe stop does not wait
                self.queue.append(
                    self._frame(c.status.frame_id, c.status.encode(("Disabled", "None", 0.0, 0, 1)))
                )
        elif msg.arbitration_id == c.command.frame_id:
            self.k += 1
            self.queue.append(
                self._frame(c.feedback.frame_id, c.feedback.encode((self.k, self.k, self.k, 0)))
            )

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0), False) if self.queue else (None, False)


def timed(fn: Any) -> tuple[dict[str, Any], float]:
    start = time.perf_counter()
    summary = fn().as_dict()  # the benchmark adds its own figures
    return summary, time.perf_counter() - start


def instant(seconds: float, fast: bool = True) -> dict[str, Any]:
    """The tick alone, against a bus that answers each command at once; ``fast=False``: the
    old path (cantools encode and decode, ``cantools.autosar``'s CRC)."""
    codec = Codec() if fast else CantoolsCodec()
    settings = load_settings(None, {"duration_s": seconds})
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    bus = InstantDrive(codec)
    try:
        summary, wall = timed(
            lambda: run_loop(
                Run(
                    settings,
                    make_loop(settings, bus, [Axis(BuiltinProfile(codec, 16), ctrl)], codec.telemetry),
                )
            )
        )
    finally:
        bus.shutdown()
    summary["realtime_factor"] = seconds / wall
    return summary


class AllocationsPerTick(InstantDrive):
    """The instant bus, taking tracemalloc's figures as each command arrives: from one
    command to the next is one whole tick (the wait, the feedback taken in, the command
    made and sent), whatever the build (a compiled loop's methods cannot be wrapped)."""

    def __init__(self, codec: Codec, skip: int = 100) -> None:
        super().__init__(codec)
        self.skip = skip  # ticks of the run's fixed memory, first
        self.peaks: list[int] = []
        self.kept: list[int] = []
        self.start = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        import tracemalloc

        if msg.arbitration_id == self.codec.command.frame_id and tracemalloc.is_tracing():
            current, peak = tracemalloc.get_traced_memory()
            if self.k > self.skip:
                self.peaks.append(peak - self.start)
                self.kept.append(current - self.start)
            tracemalloc.reset_peak()
            self.start = current
        super().send(msg, timeout)


def tick_bytes(seconds: float = 2.0) -> dict[str, float]:
    """What a tick allocates on the instant bus, by tracemalloc (its own run, untimed):
    each tick's peak above the memory in use when the previous command went out, which
    counts every object alive at once in it (both frames and the rest), and what stays."""
    import statistics
    import tracemalloc

    codec = Codec()
    settings = load_settings(None, {"duration_s": seconds, "telemetry_every": 0})
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    bus = AllocationsPerTick(codec)
    loop = make_loop(settings, bus, [Axis(BuiltinProfile(codec, 16), ctrl)])
    tracemalloc.start()
    try:
        run_loop(Run(settings, loop))
    finally:
        tracemalloc.stop()
        bus.shutdown()
    peaks, kept = sorted(bus.peaks), bus.kept
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    frame = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False)
    message = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    del frame
    return {
        "peak_median_bytes": statistics.median(peaks),
        "peak_p99_bytes": peaks[int(0.99 * len(peaks))],
        "kept_mean_bytes": statistics.mean(kept),
        "message_bytes": message,
    }


def emulator_bus(seconds: float) -> dict[str, Any]:
    """Lockstep through the in-process emulator bus (``interface: emulator``)."""
    bus = {"interface": "emulator", "channel": "default"}
    summary, wall = timed(lambda: run_controller(None, {"duration_s": seconds}, bus, threading.Event()))
    summary["realtime_factor"] = seconds / wall
    return summary


def virtual_lockstep(seconds: float) -> dict[str, Any]:
    codec = Codec()
    settings: DriveSettings = load_settings(None, {"duration_s": seconds, "feedback_wait_s": 5.0})
    node_bus = can.Bus(interface="virtual", channel="bench")
    ctrl_bus = can.Bus(interface="virtual", channel="bench")
    node = DriveNode(EmulatorSettings(mode="lockstep"), node_bus, codec)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    ctrl = AdaptiveController(settings.controller_config(codec.torque_resolution), settings.make_reference())
    try:
        summary, wall = timed(
            lambda: run_loop(
                Run(
                    settings,
                    make_loop(settings, ctrl_bus, [Axis(BuiltinProfile(codec, 16), ctrl)], codec.telemetry),
                )
            )
        )
    finally:
        node.stop.set()
        thread.join()
        node_bus.shutdown()
        ctrl_bus.shutdown()
    summary["realtime_factor"] = seconds / wall
    return summary


def over_server(
    seconds: float,
    mode: str,
    workdir: Path,
    rate_hz: float = 1000.0,
    plant: str = "lugre",
    controller: dict[str, Any] | None = None,
    realtime: dict[str, Any] | None = None,
    pinned: bool = False,
    server: str = "socketcand",
) -> dict[str, Any]:
    """The emulator in its own process behind its loopback server, the controller against
    it; ``pinned``: both on one CPU (set before the emulator is spawned, which inherits it);
    ``server``: ``socketcand`` (the emulator's), ``remote`` (python-can-remote's, the old
    one: ``scripts/remote_emulator.py``) or ``vcan0`` (no server: both on the kernel bus)."""
    import os

    every = os.sched_getaffinity(0)
    if pinned:
        os.sched_setaffinity(0, {min(every)})
    config: dict[str, Any] = {"mode": mode, "plant": plant, "rate_hz": rate_hz}
    if server != "vcan0":
        config["serve"] = {"host": "127.0.0.1", "port": 0}
    path = workdir / f"emulator-{mode}-{plant}-{server}.yaml"
    path.write_text(yaml.safe_dump(config))
    log = workdir / f"emulator-{mode}-{plant}-{server}.log"
    argv = {
        "remote": [sys.executable, "-m", "scripts.remote_emulator", str(path)],
        "vcan0": [
            sys.executable,
            "-m",
            "emulator",
            "run",
            "--config",
            str(path),
            "-i",
            "socketcan",
            "-c",
            "vcan0",
            "--exit-with-parent",
        ],
    }.get(server)
    emulator = Emulator(path, log, argv)
    overrides: dict[str, Any] = {
        "duration_s": seconds,
        "rate_hz": rate_hz,
        **({"feedback_wait_s": 30.0} if mode == "lockstep" else {}),
    }
    # the served motor's inertia and torque limit, stated as a bus not the emulator's own asks
    overrides["controller"] = {"inertia": 1.0, "torque_limit": 100.0, **(controller or {})}
    if realtime:
        overrides["realtime"] = realtime
    try:
        if server == "vcan0":
            emulator.wait_for("emulator: ", timeout=120.0)
            bus = {"interface": "socketcan", "channel": "vcan0"}
        else:
            url = emulator.wait_for("emulator: serving", timeout=120.0)
            bus = {"interface": "remote" if server == "remote" else "socketcand", "channel": url}
        summary, wall = timed(lambda: run_controller(None, overrides, bus, threading.Event()))
    finally:
        report = emulator.stop()
        os.sched_setaffinity(0, every)
    summary["realtime_factor"] = seconds / wall
    summary["watchdog_faults"] = report.get("watchdog_faults")
    return summary


SERVERS = {"socketcand server": "socketcand", "python-can-remote server (old)": "remote"}
REALTIME_OPTIONS: dict[str, dict[str, Any]] = {
    "gc frozen only (default)": {},
    "timer slack 1 us": {"timer_slack_ns": 1000},
    "SCHED_FIFO 50": {"fifo_priority": 50},
    "pinned to CPU 1": {"cpu": 1},
    "memory locked": {"lock_memory": True},
}
RECOMMENDED = {"timer_slack_ns": 1000, "fifo_priority": 50, "cpu": 1, "lock_memory": True}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--realtime-seconds", type=float, default=20.0, help="each realtime option alone")
    parser.add_argument("--recommended-seconds", type=float, default=60.0, help="the recommended set")
    parser.add_argument("--lockstep-seconds", type=float, default=10.0)
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument(
        "--guest",
        action="store_true",
        help="only lockstep on vcan0 against the socketcand server (inside scripts/vcan_guest.py)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs of each pair compared side by side")
    args = parse(parser, argv, realtime_seconds=0.5, recommended_seconds=0.5, lockstep_seconds=0.5, repeats=1)
    lock = args.lockstep_seconds
    if args.guest:
        return guest(lock, args.json)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        plan: dict[str, Any] = {}
        for i in range(args.repeats):
            plan[f"tick alone, old path (cantools), run {i + 1}"] = lambda: instant(lock, fast=False)
            plan[f"tick alone, new path, run {i + 1}"] = lambda: instant(lock, fast=True)
        plan["lockstep, in-process emulator bus"] = lambda: emulator_bus(lock)
        plan["lockstep, virtual bus, emulator thread"] = lambda: virtual_lockstep(lock)
        for i in range(args.repeats):  # the new server and the old, interleaved
            for name, server in SERVERS.items():
                plan[f"lockstep, {name}, one CPU, run {i + 1}"] = lambda v=server: over_server(
                    lock, "lockstep", work, pinned=True, server=v
                )
        for name, server in SERVERS.items():
            plan[f"lockstep, {name}, two CPUs"] = lambda v=server: over_server(
                lock, "lockstep", work, server=v
            )
        for name, options in REALTIME_OPTIONS.items():
            plan[f"real time {args.realtime_seconds:g} s, {name}"] = lambda o=options: over_server(
                args.realtime_seconds, "realtime", work, realtime=o
            )
        plan[f"real time {args.recommended_seconds:g} s, recommended: all four"] = lambda: over_server(
            args.recommended_seconds, "realtime", work, realtime=RECOMMENDED
        )
        runs = {}
        for name, fn in plan.items():
            calib_ms = 1e3 * calibration(150_000)
            runs[name] = {**fn(), "calibration_ms": calib_ms}
            print(f"{name}: done", file=sys.stderr)
    cols = ["run", *KEYS, "realtime_factor", "watchdog_faults", "calibration_ms"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for name, s in runs.items():
        cells = [name]
        for key in cols[1:]:
            v = s.get(key)
            cells.append("" if v is None else (f"{v:.1f}" if isinstance(v, float) else str(v)))
        print("| " + " | ".join(cells) + " |")
    old = [s for n, s in runs.items() if "old path" in n]
    new = [s for n, s in runs.items() if "new path" in n]
    for q in ("p50", "p99"):
        ratios = [
            o[f"tick_compute_{q}_us"] / n[f"tick_compute_{q}_us"] for o, n in zip(old, new, strict=True)
        ]
        print(f"tick compute {q}, old / new, pair by pair: " + ", ".join(f"{r:.2f}" for r in ratios))
    ratio(runs, "socketcand server", "python-can-remote server (old)", "cross-process lockstep, one CPU")
    b = tick_bytes()
    runs["bytes a tick allocates (tracemalloc)"] = b
    print(
        f"a tick's peak allocation above its start, instant bus: median {b['peak_median_bytes']:.0f} B, "
        f"p99 {b['peak_p99_bytes']:.0f} B; in use after a tick minus before it, "
        f"mean {b['kept_mean_bytes']:.1f} B; "
        f"one can.Message of 8 bytes: {b['message_bytes']} B (two a tick: the feedback, the command)"
    )
    notes = {n: s["notes"] for n, s in runs.items() if s.get("notes")}
    for name, said in notes.items():
        print(f"{name}: {'; '.join(said)}")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": " ".join(sys.argv), "runs": runs}, indent=2))
    return 0


def ratio(runs: dict[str, dict[str, Any]], new: str, old: str, what: str) -> None:
    """The real-time factor of ``new`` over ``old``, pair by pair (runs named ``..., run N``)."""
    pairs = [
        (s["realtime_factor"], runs[n.replace(new, old)]["realtime_factor"])
        for n, s in runs.items()
        if new in n and "run " in n and n.replace(new, old) in runs
    ]
    if pairs:
        print(
            f"{what}: real-time factor {new} / {old}, pair by pair: "
            + ", ".join(f"{a:.3g}x / {b:.3g}x = {a / b:.2f}" for a, b in pairs)
        )


def guest(seconds: float, out: str | None) -> int:
    """Inside the qemu guest: lockstep with both processes on vcan0, against the same through
    the socketcand server, interleaved; the guest is slow, so only the ratio means anything."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        runs = {}
        for i in range(2):
            for name, server in {"vcan0": "vcan0", "socketcand server": "socketcand"}.items():
                key = f"guest lockstep, {name}, run {i + 1}"
                runs[key] = over_server(seconds, "lockstep", work, server=server)
                print(f"{key}: {runs[key]['realtime_factor']:.3f}x real time", file=sys.stderr)
    ratio(runs, "vcan0", "socketcand server", "inside the guest (software emulation, ~50x slower)")
    if out:
        Path(out).write_text(json.dumps({"command": " ".join(sys.argv), "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
