"""``drive run`` on several buses (``buses:``): one loop over every bus, each with its own
port and log channel, equal to the same axes run bus by bus; one bus's fault stops all."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import yaml

from drive.errors import ConfigError
from drive.runtime.app import run_controller
from drive.runtime.stats import RunSummary
from drive.settings.buses import several_buses

TICKS = 600


def emulator_file(tmp_path: Path, name: str, **settings: Any) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"plant": "coulomb", **settings}))
    return str(path)


def two_buses(tmp_path: Path) -> list[dict[str, Any]]:
    """A built-in drive on one bus, two ODrives on another, each bus its own emulator."""
    builtin = emulator_file(tmp_path, "left", initial_position=0.1)
    odrive = emulator_file(
        tmp_path, "right", profile="odrive", axes=[{"node_id": 1}, {"node_id": 2, "initial_position": -0.2}]
    )
    return [
        {"name": "left", "bus": {"interface": "emulator", "channel": builtin}},
        {
            "name": "right",
            "bus": {"interface": "emulator", "channel": odrive},
            "profile": "odrive",
            "telemetry_every": 0,
            "axes": [
                {"node_id": 1},
                {"node_id": 2, "reference": {"type": "sine", "params": {"amplitude": 0.3}}},
            ],
        },
    ]


def run(tmp_path: Path, settings: dict[str, Any], name: str = "controller") -> RunSummary:
    path = tmp_path / f"controller-{name}.yaml"
    path.write_text(yaml.safe_dump(settings))
    return run_controller(str(path), {}, {}, threading.Event())


def per_axis(summary: RunSummary, alone: str = "") -> dict[str, tuple[float, ...]]:
    """Each axis's estimates, tracking and last sample (``alone``: the name of a run's one axis)."""
    axes = summary.axes or {alone: summary}
    return {
        name: (
            a.theta1_hat,
            a.theta2_hat,
            a.rms_tracking_error,
            a.max_tracking_error,
            float(a.last_sample or 0),
        )
        for name, a in axes.items()
    }


def test_lockstep_over_two_buses_equals_each_bus_run_alone_to_the_bit(tmp_path: Path) -> None:
    entries = two_buses(tmp_path)
    shared = {"duration_s": TICKS / 1000, "log": {"file": str(tmp_path / "both.blf")}}
    both = run(tmp_path, {**shared, "buses": entries}, "both")
    assert both.error is None and both.stop_reason == "duration reached", both.stop_reason
    assert both.zero_torque is not None and both.zero_torque.startswith(
        "zero torque delivered and acknowledged"
    )
    together = per_axis(both)
    assert set(together) == {"left.node0", "right.node1", "right.node2"}
    alone: dict[str, tuple[float, ...]] = {}
    for entry in entries:
        single = {k: v for k, v in entry.items() if k != "name"}
        log = {"file": str(tmp_path / f"{entry['name']}.blf")}
        s = run(tmp_path, {"duration_s": TICKS / 1000, "log": log, "buses": [single]}, entry["name"])
        assert s.stop_reason == "duration reached", s.stop_reason
        alone |= {f"{entry['name']}.{k.split('.', 1)[1]}": v for k, v in per_axis(s, "bus0.node0").items()}
    assert together == alone
    assert all(math.isfinite(v[2]) and v[4] >= TICKS - 1 for v in together.values()), together
    # one log, each frame on its bus's channel: the ODrives' ids on channel 1 alone
    with can.LogReader(str(tmp_path / "both.blf")) as reader:
        channels: dict[int, set[int]] = {}
        for msg in reader:
            channels.setdefault(int(msg.channel), set()).add(msg.arbitration_id)
    assert set(channels) == {0, 1}, channels
    assert 0x029 in channels[1] and 0x049 in channels[1] and 0x029 not in channels[0], channels


@pytest.mark.parametrize(
    ("bus", "fault", "said"),
    [
        (0, {"silence_s": 10.0}, "no valid encoder feedback"),
        (1, {"drive_fault": True}, "the drive reports a fault"),
    ],
)
def test_one_bus_silent_or_faulted_stops_every_bus_and_names_it(
    tmp_path: Path, bus: int, fault: dict[str, Any], said: str
) -> None:
    entries = two_buses(tmp_path)
    faulty = entries[bus]["bus"]["channel"]  # its drives fall silent, or fault, after 0.2 s
    data = yaml.safe_load(Path(faulty).read_text())
    Path(faulty).write_text(yaml.safe_dump({**data, "faults": {"start_s": 0.2, **fault}}))
    s = run(tmp_path, {"duration_s": 2.0, "feedback_wait_s": 0.2, "buses": entries})
    name, other = ("left", "right") if bus == 0 else ("right", "left")
    assert s.error is not None and said in s.error and f"{name}.node" in s.error, s.error
    assert other not in s.error, s.error
    assert 150 <= s.ticks < 400, s.ticks  # stopped at once, not at the duration
    # every bus's drives were sent their zero; the other bus's, still answering, said it stopped
    z = s.zero_torque
    assert z is not None and z.startswith(("zero torque sent", "zero torque delivered")), z
    assert z.startswith("zero torque delivered") or other not in z.split(" by ")[-1], z


@pytest.mark.parametrize(
    ("entries", "said"),
    [
        (
            [
                {"bus": {"interface": "virtual", "channel": "a"}},
                {"bus": {"interface": "virtual", "channel": "a"}},
            ],
            "buses[1]: names the bus virtual a, as buses[0] is: one bus, one entry",
        ),
        (
            [
                {
                    "bus": {"interface": "virtual", "channel": "a"},
                    "profile": "odrive",
                    "axes": [{"node_id": 1}],
                },
                {
                    "bus": {"interface": "virtual", "channel": "a"},
                    "profile": "mit",
                    "mit": {"preset": "ak80-9"},
                    "axes": [{"node_id": 1}],
                },
            ],
            "buses[1]: names the bus virtual a, as buses[0] is",
        ),
        (
            [
                {
                    "bus": {"interface": "virtual", "channel": "a"},
                    "profile": "odrive",
                    "axes": [{"node_id": 1}, {"node_id": 1}],
                }
            ],
            "buses[0]",
        ),
        (
            [{"bus": {"interface": "virtual", "channel": "a"}, "rate_hz": 500}],
            "buses[0]: rate_hz: one loop ticks every bus",
        ),
        ([], "buses: expected a list of buses' settings"),
    ],
)
def test_a_bad_buses_list_is_refused_in_one_line(tmp_path: Path, entries: list[Any], said: str) -> None:
    path = tmp_path / "buses.yaml"
    path.write_text(yaml.safe_dump({"buses": entries}))
    with pytest.raises(ConfigError) as err:
        several_buses(path, {})
    assert said in str(err.value) and "\n" not in str(err.value), err.value
    out = subprocess.run(
        [sys.executable, "-m", "drive", "run", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and said in out.stderr and len(out.stderr.strip().splitlines()) == 1, (
        out.stderr
    )


def test_the_python_api_runs_one_loop_over_the_buses_it_is_given(tmp_path: Path) -> None:
    import drive

    entries = two_buses(tmp_path)
    buses = [can.Bus(interface="emulator", channel=e["bus"]["channel"]) for e in entries]
    try:
        with pytest.raises(drive.UsageError, match="2 buses, and the settings name 1 under buses"):
            drive.Loop(buses, {"buses": entries[:1]})
        with drive.Loop(buses, {"buses": entries}) as loop:
            loop.run(0.3)
        s = loop.summary()
    finally:
        for bus in buses:
            bus.shutdown()
    assert s.stop_reason == "duration reached" and s.ticks == 300, s.stop_reason
    assert set(s.axes or {}) == {"left.node0", "right.node1", "right.node2"}
    assert set(loop.estimates()) == {"left.node0", "right.node1", "right.node2"}


def test_a_log_of_two_buses_reads_each_axis_as_its_bus_alone_logged_it(tmp_path: Path) -> None:
    """``read_log`` (and so ``drive tune`` and ``drive report``) of ``right.node2`` in the
    log of both buses, by the run record beside it: the frames of its bus's channel, read
    with its bus's settings, equal to the bit to the log of that bus run alone."""
    import drive

    entries = two_buses(tmp_path)
    run(tmp_path, {"duration_s": TICKS / 1000, "log": {"file": str(tmp_path / "both.blf")}, "buses": entries})
    single = {k: v for k, v in entries[1].items() if k != "name"}
    log = {"file": str(tmp_path / "alone.blf")}
    run(tmp_path, {"duration_s": TICKS / 1000, "log": log, "buses": [single]}, "alone")
    for name, inner in (("right.node2", "bus0.node2"), ("right.node1", "bus0.node1")):
        both, alone = (
            drive.read_log(tmp_path / "both.blf", axis=name),
            drive.read_log(tmp_path / "alone.blf", axis=inner),
        )
        assert both.index.size > TICKS - 10
        for field in ("index", "counts", "position", "samples_since", "torque_sum", "torque"):
            assert np.array_equal(getattr(both, field), getattr(alone, field), equal_nan=True), (name, field)
    first = drive.read_log(tmp_path / "both.blf")  # the first bus's first axis, by default
    left = drive.read_log(tmp_path / "both.blf", axis="left.node0")
    node2 = drive.read_log(tmp_path / "both.blf", axis="right.node2")  # from -0.2 rad, on a sine
    assert first.index.size > TICKS - 10 and np.array_equal(first.position, left.position)
    assert not np.array_equal(first.position[:100], node2.position[:100])
    with pytest.raises(ConfigError, match="no bus 'middle' in the run's buses"):
        drive.read_log(tmp_path / "both.blf", axis="middle.node1")


def test_drive_monitor_plays_each_axis_of_a_two_bus_log_from_its_own_bus(tmp_path: Path) -> None:
    """``drive monitor --axis right.node2`` of the log of both buses: the frames of that
    bus's channel alone, read with its bus's settings (an ODrive's), none refused; and an
    axis the settings do not have is refused in one line."""
    log = tmp_path / "both.blf"
    run(tmp_path, {"duration_s": TICKS / 1000, "log": {"file": str(log)}, "buses": two_buses(tmp_path)})
    config = str(tmp_path / "controller-controller.yaml")
    with can.LogReader(str(log)) as reader:
        per_channel = Counter(int(msg.channel) for msg in reader)

    def monitor(axis: str) -> subprocess.CompletedProcess[str]:
        command = ["drive", "monitor", "--config", config, "--log", str(log), "--axis", axis, "--every", "5"]
        return subprocess.run([sys.executable, "-m", *command], capture_output=True, text=True, timeout=60)

    seen = {}
    for axis, channel in (("left", 0), ("right.node1", 1), ("right.node2", 1)):
        shown = monitor(axis)
        assert shown.returncode == 0, shown.stderr
        assert f"bus         {per_channel[channel]} frames, 0 refused, 0 samples lost" in shown.stdout, axis
        position = next(line for line in shown.stdout.splitlines() if line.startswith("position"))
        seen[axis] = position.split()[1]
    assert len(set(seen.values())) == 3  # three axes, three positions
    for axis, said in (
        ("middle.node1", "no bus 'middle' for axis 'middle.node1'; expected an axis of left, right"),
        ("right.node9", "no axis 'right.node9'; expected one of right.node1, right.node2"),
    ):
        refused = monitor(axis)
        assert refused.returncode == 2 and refused.stderr == f"drive: error: {config}: {said}\n"
