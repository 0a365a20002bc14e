"""Several axes on one bus: each its own node id, observer, gains and reference."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import yaml

from drive.runtime.app import run_controller
from drive.runtime.stats import RunSummary
from drive.settings.emulator import EmulatorSettings
from tests.conftest import EMULATED_MOTOR, run_against_nodes, run_cli

AXES = [
    {"node_id": 1, "controller": {"k1": 3.0, **EMULATED_MOTOR}, "reference": {"type": "chirp"}},
    {
        "node_id": 2,
        "controller": {"k1": 7.0, "alpha1": 400.0, "alpha2": 40.0, **EMULATED_MOTOR},
        "reference": {"type": "sine", "params": {"amplitude": 0.5, "frequency": 1.0}},
    },
]
PLANTS = {1: "lugre", 2: "coulomb"}


def run(make_bus: Callable[[str], can.BusABC], channel: str, axes: list[dict[str, Any]]) -> RunSummary:
    nodes = [
        EmulatorSettings(
            mode="lockstep",
            profile="odrive",
            node_id=a["node_id"],
            plant=PLANTS[a["node_id"]],
        )
        for a in axes
    ]
    summary, _ = run_against_nodes(
        make_bus, channel, nodes, {"profile": "odrive", "axes": axes, "duration_s": 1.5}
    )
    return summary


def test_two_axes_run_and_each_equals_its_run_alone(virtual_buses: Callable[[str], can.BusABC]) -> None:
    both = run(virtual_buses, "axes-both", AXES)
    assert both.error is None
    assert both.ticks == 1500
    assert set(both.axes) == {"node1", "node2"}
    assert both.axes["node1"].theta1_hat != both.axes["node2"].theta1_hat
    for spec in AXES:
        alone = run(virtual_buses, f"axes-alone-{spec['node_id']}", [spec])
        name = f"node{spec['node_id']}"
        for key in ("theta1_hat", "theta2_hat", "rms_tracking_error"):
            assert getattr(both.axes[name], key) == getattr(alone, key), (name, key)


def test_two_axes_through_the_emulator_process(emulator_process: Callable[..., Any]) -> None:
    emu, url = emulator_process(
        mode="lockstep",
        profile="odrive",
        axes=[{"node_id": 1, "plant": "lugre"}, {"node_id": 2, "plant": "coulomb"}],
    )
    summary = run_controller(
        None,
        {
            "profile": "odrive",
            "axes": AXES,
            "duration_s": 1.0,
            "feedback_wait_s": 5.0,
            "telemetry_every": 0,
        },
        {"interface": "socketcand", "channel": url},
        threading.Event(),
    )
    report = emu.stop()
    assert summary.error is None, summary
    assert summary.ticks == 1000
    assert set(report["axes"]) == {"node1", "node2"}
    assert report["watchdog_faults"] == 0
    assert all(r["state"] == "Disabled" for r in report["axes"].values())


def test_several_axes_need_node_ids(tmp_path: Path) -> None:
    path = tmp_path / "axes.yaml"
    path.write_text(yaml.safe_dump({"axes": [{"node_id": 1}, {"node_id": 2}]}))
    proc = run_cli("-m", "drive", "run", "--config", str(path))
    assert proc.returncode == 2
    assert "the builtin profile has fixed ids; several axes need profile odrive" in proc.stderr
    path.write_text(yaml.safe_dump({"profile": "odrive", "axes": [{"node_id": 1}, {"node_id": 1}]}))
    proc = run_cli("-m", "drive", "run", "--config", str(path))
    assert proc.returncode == 2
    assert "expected distinct node ids, got [1, 1]" in proc.stderr


def test_bus_load_warning_counts_the_axes(tmp_path: Path) -> None:
    path = tmp_path / "eight.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "profile": "odrive",
                "telemetry_every": 0,
                "enable_timeout_s": 0.1,
                "axes": [{"node_id": i} for i in range(8)],
            }
        )
    )
    proc = run_cli(
        "-m", "drive", "run", "--config", str(path), "-i", "virtual", "-c", "nobody", "-b", "500000"
    )
    assert "drive: warning: bus load" in proc.stderr
    assert "for 8 axes at 1000 Hz on 500 kbit/s: the bus cannot carry it" in proc.stderr
    one = tmp_path / "one.yaml"
    one.write_text(yaml.safe_dump({"profile": "odrive", "telemetry_every": 0, "enable_timeout_s": 0.1}))
    proc = run_cli(
        "-m", "drive", "run", "--config", str(one), "-i", "virtual", "-c", "nobody", "-b", "500000"
    )
    assert "warning" not in proc.stderr


def test_each_axis_takes_the_top_levels_controller_and_reference_under_its_own(tmp_path: Path) -> None:
    """A top-level ``controller:`` means every axis, as it means the one axis of a file
    without ``axes``: an axis's own keys over it, the top-level reference where it has none.
    Before, the axes silently ran on the defaults (a 100 N m torque limit)."""
    from drive.settings.controller import load_settings

    data = {
        "profile": "odrive",
        "controller": {"torque_limit": 2.0, "inertia": 0.01, "k1": 5.0},
        "reference": {"type": "sine", "params": {"amplitude": 0.2, "frequency": 2.0}},
        "axes": [{"node_id": 1}, {"node_id": 2, "controller": {"k1": 9.0}, "reference": {"type": "chirp"}}],
    }
    one, two = load_settings(None, data).axis_list()
    assert (one.controller.torque_limit, one.controller.inertia, one.controller.k1) == (2.0, 0.01, 5.0)
    assert (two.controller.torque_limit, two.controller.inertia, two.controller.k1) == (2.0, 0.01, 9.0)
    assert one.reference.type == "sine" and one.reference.params["amplitude"] == 0.2
    assert two.reference.type == "chirp" and two.reference.params == {}
    assert load_settings(None, data).unstated() == []  # a real bus's refusal of unstated axes
    # the command line's top-level keys reach every axis that does not state its own
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    laid = load_settings(path, {"controller": {"torque_limit": 0.5, "k1": 1.0}})
    limits = [(a.controller.torque_limit, a.controller.k1) for a in laid.axis_list()]
    assert limits == [(0.5, 1.0), (0.5, 9.0)]


def test_each_emulated_drive_takes_the_top_levels_motor_under_its_own(tmp_path: Path) -> None:
    from drive.settings.emulator import load_emulator_settings

    path = tmp_path / "emulator.yaml"
    top = {"plant": "coulomb", "inertia": 0.01, "lugre": {"sigma0": 1000.0}}
    axes = [{"node_id": 1}, {"node_id": 2, "inertia": 0.5, "lugre": {"sigma1": 2.0}}]
    path.write_text(yaml.safe_dump({"profile": "odrive", **top, "axes": axes}))
    one, two = load_emulator_settings(str(path)).per_axis()
    assert (one.plant, one.inertia, one.lugre.sigma0) == ("coulomb", 0.01, 1000.0)
    assert (two.plant, two.inertia, two.lugre.sigma0, two.lugre.sigma1) == ("coulomb", 0.5, 1000.0, 2.0)


def test_two_lockstep_odrives_replay_to_their_own_final_estimates(tmp_path: Path) -> None:
    """``drive tune`` on the log of two ODrives in lockstep lands each axis on its run's
    final estimates, its commands beyond the drives' own 1 N m limit or not.  The replay
    once waited for eight positions timed before the run, as against a drive on its own
    clock, where the loop's wait against a lockstep peer ends at once: it then began 8
    samples late (0.005 and 0.044 off)."""
    import drive as api
    from drive.tuning.tune import tune

    for limit in (1.0, 100.0):
        log = tmp_path / f"run{limit:g}.blf"
        bus = can.Bus(
            interface="emulator",
            channel="default",
            profile="odrive",
            axes=[{"node_id": 1}, {"node_id": 2}],
            torque_limit=1.0,
        )
        controller = {"torque_limit": limit, "inertia": 1.0, "k1": 7.0}
        settings = {"profile": "odrive", "telemetry_every": 0, "duration_s": 1.0, "controller": controller}
        try:
            with api.Loop(bus, {**settings, "axes": [{"node_id": 1}, {"node_id": 2}]}, log=log) as loop:
                loop.run()
        finally:
            bus.shutdown()
        assert loop.summary().error is None and loop.summary().ticks == 1000
        for axis in ("node1", "node2"):
            report = tune(log, None, None, None, None, progress=False, axis=axis)
            online = next(c for c in report["candidates"] if c["online"])
            assert report["samples"] == 1000 and online["final_max_rel_error"] == 0.0, (limit, axis)
