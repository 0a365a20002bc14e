"""Tuning from logged traffic: exact replay, formats, missing frames, reports."""

from __future__ import annotations

import itertools
import json
import math
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import yaml

from drive.errors import ConfigError
from drive.protocol.codec import Codec
from drive.runtime.app import run_controller
from drive.settings.controller import load_settings
from drive.settings.emulator import EmulatorSettings
from drive.tuning.traffic import read_log
from drive.tuning.tune import tune
from emulator.drives.node import DriveNode
from scripts.predict_gains import run as emulated_run
from tests.conftest import run_cli

DURATION = 2.0


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lockstep run on the in-process virtual bus, logged as .blf with its settings beside."""
    folder = tmp_path_factory.mktemp("run")
    log = folder / "traffic.blf"
    settings = {
        "duration_s": DURATION,
        "controller": {"k1": 3.0},
        "feedback_wait_s": 5.0,
        "log": {"file": str(log)},
    }
    (folder / "controller.yaml").write_text(yaml.safe_dump(settings))
    node_bus = can.Bus(interface="virtual", channel="tuning")
    node = DriveNode(EmulatorSettings(mode="lockstep", truth=True), node_bus, Codec())
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    try:
        summary = run_controller(
            str(folder / "controller.yaml"),
            {},
            {"interface": "virtual", "channel": "tuning"},
            threading.Event(),
        )
    finally:
        node.stop.set()
        thread.join(timeout=5)
        node_bus.shutdown()
    assert summary.error is None
    return log


def convert(src: Path, dst: Path, keep: Callable[[int, can.Message], bool] = lambda i, m: True) -> None:
    writer = can.Logger(str(dst))
    try:
        for i, msg in enumerate(can.LogReader(str(src))):
            if keep(i, msg):
                writer.on_message_received(msg)
    finally:
        writer.stop()


def test_replay_with_online_gain_reproduces_logged_telemetry(logged_run: Path) -> None:
    report = tune(logged_run, None, None, None, None, progress=False)
    # the run as the controller saw it: one sample per tick, up to the safe stop
    assert report["samples"] == round(DURATION * 1000)
    assert report["unanswered_samples"] == 0
    assert report["feedback_gaps"] == report["command_gaps"] == report["invalid_frames"] == 0
    assert report["torque_inferred_samples"] == 0  # every sample's torque as the drive reported it
    online = [c for c in report["candidates"] if c["online"]]
    assert len(online) == 1 and online[0]["k1"] == 3.0
    assert online[0]["telemetry_max_rel_error"] < 1e-6  # float32 telemetry
    assert {c["k1"] for c in report["candidates"]} == {1.0, 3.0, 7.0}
    assert report["truth_frames"] > 0
    assert all(c["true_speed_rms_error"] is not None for c in report["candidates"])
    assert report["recommended"]["k1"] in (1.0, 3.0, 7.0)
    assert report["warning"] is None


def test_a_log_without_its_settings_is_said_so_and_claims_no_online_gain(
    logged_run: Path, tmp_path: Path
) -> None:
    """Alone in a folder, the log's run settings are unknown: the defaults' k1 = 1 is not
    passed off as the run's own gain (a 22x mismatch against the telemetry, before)."""
    alone = tmp_path / "traffic.blf"
    alone.write_bytes(logged_run.read_bytes())
    proc = run_cli("-m", "drive", "tune", str(alone), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        f"drive: warning: {alone}: no run record or controller.yaml beside the log and no --config: "
        "the run's gains, encoder and rate are taken as the defaults, and no candidate is compared "
        "with the logged telemetry as the online one"
    )
    assert "*" not in proc.stdout and "online gain" not in proc.stdout


def test_same_run_in_other_formats_gives_same_replay(logged_run: Path, tmp_path: Path) -> None:
    reference = tune(logged_run, None, str(logged_run.parent / "controller.yaml"), [3.0], None, False)
    for suffix in (".asc", ".log"):
        other = tmp_path / f"traffic{suffix}"
        convert(logged_run, other)
        got = tune(other, None, str(logged_run.parent / "controller.yaml"), [3.0], None, False)
        for key in ("theta1_hat", "theta2_hat", "residual_rms_counts", "telemetry_max_rel_error"):
            assert got["candidates"][0][key] == pytest.approx(reference["candidates"][0][key], rel=1e-9), key


def test_log_with_frames_removed_reports_gaps_and_replays(logged_run: Path, tmp_path: Path) -> None:
    codec = Codec()
    dropped_fb = {100, 500, 501, 1200}  # feedback frames by their order in the log
    dropped_cmd = {300, 1500}
    seen = {"fb": -1, "cmd": -1}

    def keep(_: int, msg: can.Message) -> bool:
        if msg.arbitration_id == codec.feedback.frame_id:
            seen["fb"] += 1
            return seen["fb"] not in dropped_fb
        if msg.arbitration_id == codec.command.frame_id:
            seen["cmd"] += 1
            return seen["cmd"] not in dropped_cmd
        return True

    holed = tmp_path / "holed.blf"
    convert(logged_run, holed, keep)
    run = read_log(holed)
    assert run.feedback_gaps == len(dropped_fb)
    assert run.command_gaps == len(dropped_cmd)
    assert run.samples == round(DURATION * 1000) - len(dropped_fb)
    # two positions whose answers are missing; the drive's reports of those commands are
    # dropped, and the torque over their samples inferred like that over the lost ones
    assert run.unanswered == len(dropped_cmd)
    assert run.inferred >= len(dropped_fb) + len(dropped_cmd)
    report = tune(holed, None, str(logged_run.parent / "controller.yaml"), [3.0], None, False)
    full = tune(logged_run, None, str(logged_run.parent / "controller.yaml"), [3.0], None, False)
    assert report["feedback_gaps"] == 4 and report["command_gaps"] == 2
    # the replay spans the holes: the estimates stay close to the complete log's
    assert report["candidates"][0]["theta2_hat"] == pytest.approx(
        full["candidates"][0]["theta2_hat"], rel=0.05
    )


def test_report_writes_plots(logged_run: Path) -> None:
    pytest.importorskip("matplotlib")
    from drive.tuning.report import make_report

    paths = make_report(logged_run.parent)
    names = {p.name for p in paths}
    assert names == {
        "tracking.png",
        "speed.png",
        "estimates.png",
        "torque.png",
        "excitation.png",
        "timing.png",
    }
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_each_plot_says_what_run_it_is_and_marks_its_end(
    logged_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Titled with run, profile, k1 and mode; the end named; applied beside commanded
    torque; the excitation's threshold drawn; no period line in lockstep."""
    pytest.importorskip("matplotlib")
    import json

    from matplotlib.figure import Figure

    from drive.tuning.report import make_report

    run = tmp_path / "run-7"
    run.mkdir()
    for name in ("traffic.blf", "controller.yaml"):
        (run / name).write_bytes((logged_run.parent / name).read_bytes())
    (run / "emulator.yaml").write_text("mode: lockstep\n")
    (run / "summary.json").write_text(json.dumps({"stop_reason": "duration reached", "error": None}))
    seen: dict[str, tuple[str, list[str]]] = {}
    save = Figure.savefig

    def record(fig: Figure, path: Any, **kwargs: Any) -> None:
        labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
        seen[Path(path).name] = (fig._suptitle.get_text() if fig._suptitle else "", labels)
        save(fig, path, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    make_report(run)
    for title, _ in seen.values():
        assert title.endswith("run-7: builtin drive, k1 = 3, vartheta = 100, lockstep"), title
    for name in ("tracking.png", "speed.png", "estimates.png", "torque.png", "excitation.png"):
        assert "end: duration reached" in seen[name][1], name
    assert {"commanded", "applied, as the drive reported (mean over the samples)"} <= set(
        seen["torque.png"][1]
    )
    assert "k1 / vartheta = 0.03" in seen["excitation.png"][1]
    assert seen["timing.png"][1] == []  # lockstep: no deadline drawn


def test_report_without_matplotlib_names_the_extra(logged_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_matplotlib(name: str, *args: object, **kwargs: object) -> object:
        if name.startswith("matplotlib"):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    from drive.tuning.report import make_report

    with pytest.raises(ImportError, match=r"friction-drive\[plots\]"):
        make_report(logged_run.parent)


def test_unreadable_log_is_named(tmp_path: Path) -> None:
    from drive.errors import ConfigError

    with pytest.raises(ConfigError, match=r"none\.blf: no such file \(a traffic log\)"):
        read_log(tmp_path / "none.blf")
    empty = tmp_path / "empty.asc"
    empty.write_text("")
    with pytest.raises(ConfigError, match=r"empty\.asc: empty file, no frames"):
        read_log(empty)
    header_only = tmp_path / "header.asc"
    header_only.write_text("date Sun Dec 13 07:00:00.000 am 2026\nbase hex  timestamps absolute\n")
    with pytest.raises(ConfigError, match="no position of the builtin drive in a run"):
        read_log(header_only)
    # a CiA 402 log: RPDO1 of node 1 shares the id 0x201 with a telemetry frame
    cia = tmp_path / "cia402.asc"
    with can.ASCWriter(str(cia)) as writer:
        for k in range(20):
            writer.on_message_received(
                can.Message(timestamp=k * 1e-3, arbitration_id=0x201, data=bytes(5), is_extended_id=False)
            )
            writer.on_message_received(
                can.Message(timestamp=k * 1e-3, arbitration_id=0x181, data=bytes(8), is_extended_id=False)
            )
    with pytest.raises(ConfigError, match=r"no position of the builtin drive in a run .* in 40 frames"):
        read_log(cia)


def test_tune_takes_the_run_folder_and_report_the_log(logged_run: Path) -> None:
    pytest.importorskip("matplotlib")
    from drive.tuning.report import make_report

    by_folder = tune(logged_run.parent, None, None, [3.0], None, progress=False)
    by_log = tune(logged_run, None, None, [3.0], None, progress=False)
    assert by_folder["candidates"] == by_log["candidates"]
    assert {p.parent for p in make_report(logged_run)} == {logged_run.parent}


def test_the_horizon_residual_ranks_gains_as_their_true_speed_error(tmp_path: Path) -> None:
    # the 20 s demo run, through the in-process emulator bus, with the emulator's truth frames
    emulated_run(tmp_path, "lugre", 20.0, truth=True)
    report = tune(tmp_path / "traffic.blf", None, None, [1.0, 3.0, 7.0], None, progress=False)
    by_horizon = [c["k1"] for c in sorted(report["candidates"], key=lambda c: c["horizon_residual_counts"])]
    by_truth = [c["k1"] for c in sorted(report["candidates"], key=lambda c: c["true_speed_rms_error"])]
    assert by_horizon == by_truth == [7.0, 3.0, 1.0]
    assert "the smallest 20-sample prediction residual" in report["recommended"]["why"]
    one_step = [c["residual_rms_counts"] for c in report["candidates"]]
    assert max(one_step) / min(one_step) < 1.02  # what the one-step residual could not tell


def test_tracking_gains_from_a_bandwidth_within_the_delay() -> None:
    from drive.tuning.tune import recommend_gains

    free = recommend_gains(100.0, 0.0)
    assert (free["alpha1"], free["alpha2"]) == (1e4, 200.0)
    assert free["phase_margin_deg"] == pytest.approx(76.3, abs=0.05)
    within = recommend_gains(100.0, 500e-6)
    assert within["bandwidth"] == 100.0 and within["phase_margin_deg"] > 45.0
    lowered = recommend_gains(5000.0, 500e-6)
    assert lowered["bandwidth"] < 5000.0
    assert lowered["phase_margin_deg"] == pytest.approx(45.0)
    assert "so w = " in lowered["why"]


DRIVES = {
    "odrive-0.5.6": ({"profile": "odrive", "firmware": "0.5.6", "node_id": 3}, None),
    "odrive-0.6": ({"profile": "odrive", "firmware": "0.6", "node_id": 3}, None),
    "cia402": ({"profile": "cia402", "node_id": 1, "clock": "local"}, None),
    "cia402-two-axes": ({}, "cia402-two-axes"),
}


@pytest.mark.parametrize("drive", DRIVES, ids=list(DRIVES))
def test_tune_reads_each_drives_log_and_its_online_candidate_is_the_run(tmp_path: Path, drive: str) -> None:
    """ODrive and CiA 402 logs are read with the loop's own profiles (placed by the drive's
    cadence, counted in SYNCs), and the replay with the run's gains lands on its final
    estimates, for every axis: the run record beside the log holds the settings and the
    rated torque its set-up read by SDO, the log itself nothing but the bus."""
    import drive as api

    profile, example = DRIVES[drive]
    examples = Path(__file__).resolve().parents[1] / "docs" / "examples"
    if example:
        channel = str(examples / f"emulator-{example}.yaml")
        settings: Any = yaml.safe_load((examples / f"controller-{example}.yaml").read_text())
        settings.pop("realtime")
    else:
        channel = "default"
        settings = {**profile, "controller": {"torque_limit": 1.0, "k1": 7.0}}
    emu = {k: v for k, v in profile.items() if k != "clock"}
    bus = can.Bus(interface="emulator", channel=channel, torque_limit=1.0, rated_torque=2.0, **emu)
    log = tmp_path / "run.blf"
    try:
        with api.Loop(bus, settings, log=log) as loop:
            loop.run(seconds=1.5)
    finally:
        bus.shutdown()
    summary = loop.summary()
    assert summary.error is None
    per_axis: dict[str, Any] = summary.axes or {"axis0": summary}
    for name, axis in per_axis.items():
        report = tune(log, None, None, None, None, progress=False, axis=name)
        assert report["axis"] == name and report["settings"].endswith("run.blf.run.json")
        online = next(c for c in report["candidates"] if c["online"])
        assert online["final_max_rel_error"] == 0.0
        assert (online["theta1_hat"], online["theta2_hat"]) == (axis.theta1_hat, axis.theta2_hat)
        assert report["samples"] == axis.last_sample - api.read_log(log, axis=name).index[0] + 1
    if len(per_axis) > 1:  # the axes are told apart: each its own estimates
        assert len({a.theta1_hat for a in per_axis.values()}) == len(per_axis)


def test_report_plots_an_odrive_run_from_its_replay(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    import drive as api
    from drive.tuning.report import make_report

    bus = can.Bus(interface="emulator", torque_limit=1.0, profile="odrive", node_id=3)
    log = tmp_path / "run.blf"
    settings = {"profile": "odrive", "node_id": 3, "controller": {"torque_limit": 1.0, "k1": 7.0}}
    try:
        with api.Loop(bus, settings, log=log) as loop:
            loop.run(seconds=0.5)
    finally:
        bus.shutdown()
    paths = make_report(log)
    assert {p.name for p in paths} >= {"tracking.png", "speed.png", "estimates.png", "torque.png"}


def test_the_grid_in_one_pass_equals_each_candidate_replayed_alone(logged_run: Path) -> None:
    """``drive tune``'s vectorised pass over the log gives each candidate what its own
    replay gives (numpy's tanh may round one ulp off math's: a few 1e-12 relative at most)."""
    import numpy as np

    from drive.tuning.replay import replay, replay_many
    from drive.tuning.tune import online_settings, replay_setup

    online = online_settings(logged_run, None)
    run = online.read()
    _, spec = online.axis(None)
    setup = replay_setup(online.settings, spec)
    grid = [(k1, v) for k1 in (1.0, 3.0, 20.0) for v in (30.0, 100.0)]
    for together, alone in zip(
        replay_many(run, setup, grid), [replay(run, setup, *g) for g in grid], strict=True
    ):
        assert (together.k1, together.vartheta) == (alone.k1, alone.vartheta)
        for key in ("x2hat", "theta1", "theta2", "excitation", "residual_counts"):
            a, b = getattr(together, key), getattr(alone, key)
            assert np.allclose(a, b, rtol=1e-9, atol=1e-12), (together.k1, together.vartheta, key)
        assert together.horizon_rms_counts == pytest.approx(alone.horizon_rms_counts, rel=1e-9)
        assert together.scores(run)["settle_s"] == alone.scores(run)["settle_s"]


@pytest.mark.parametrize("count_cell", [True, False])
def test_the_c_replay_computes_what_the_numpy_one_does(logged_run: Path, count_cell: bool) -> None:
    """The wheel's C loops and the numpy path (an editable install's) give every candidate
    the same series and scores, diverging ones included; the C ones split the candidates
    over threads, and a candidate's figures do not depend on its share."""
    import dataclasses

    from drive.tuning.replay import KERNEL_BUILT, replay, replay_many
    from drive.tuning.tune import online_settings, replay_setup

    if not KERNEL_BUILT:
        pytest.skip("the pure build: the C replay is not built (bash .ci/run tests it on the wheel)")
    online = online_settings(logged_run, None)
    run = online.read()
    _, spec = online.axis(None)
    setup = dataclasses.replace(replay_setup(online.settings, spec), count_cell=count_cell)
    grid = [(k1, v) for k1 in (0.01, 1.0, 7.0, 30.0) for v in (20.0, 100.0, 1e6)]  # 0.01: slow; 1e6: sign
    kernel, numpy_path = (
        replay_many(run, setup, grid, engine="kernel"),
        replay_many(run, setup, grid, engine="numpy"),
    )
    for k, n in zip(kernel, numpy_path, strict=True):
        for key in ("x2hat", "theta1", "theta2", "excitation", "residual_counts"):
            a, b = getattr(k, key), getattr(n, key)
            assert np.array_equal(np.isfinite(a), np.isfinite(b)), (k.k1, k.vartheta, key)
            assert np.allclose(a, b, rtol=1e-8, atol=1e-12, equal_nan=True), (k.k1, k.vartheta, key)
        assert k.horizon_rms_counts == pytest.approx(n.horizon_rms_counts, rel=1e-9, nan_ok=True)
        assert k.scores(run)["settle_s"] == n.scores(run)["settle_s"]
    alone = replay(run, setup, 7.0, 100.0)  # libm's tanh on both sides: equal to the bit
    together = kernel[grid.index((7.0, 100.0))]
    assert np.array_equal(together.x2hat, alone.x2hat) and np.array_equal(together.theta2, alone.theta2)
    with pytest.raises(ConfigError, match="replay engine 'fortran'"):
        replay_many(run, setup, grid, engine="fortran")


@pytest.mark.parametrize("samples", [1, 2, 40])
def test_a_log_shorter_than_the_horizon_replays_alike_in_both_engines(logged_run: Path, samples: int) -> None:
    """A run of fewer samples than the horizon residual's 20 (a run stopped at once): both
    engines give the same series and no horizon residual (NaN), and nothing breaks."""
    import dataclasses

    from drive.tuning.replay import KERNEL_BUILT, replay_many
    from drive.tuning.tune import online_settings, replay_setup

    if not KERNEL_BUILT:
        pytest.skip("the pure build: the C replay is not built (bash .ci/run tests it on the wheel)")
    online = online_settings(logged_run, None)
    full = online.read()
    cut = {
        f.name: getattr(full, f.name)[:samples]
        for f in dataclasses.fields(full)
        if isinstance(getattr(full, f.name), np.ndarray) and getattr(full, f.name).shape == full.index.shape
    }
    run = dataclasses.replace(full, **cut)
    _, spec = online.axis(None)
    setup = replay_setup(online.settings, spec)
    grid = [(1.0, 30.0), (7.0, 100.0), (20.0, 300.0)]
    for k, n in zip(
        replay_many(run, setup, grid, engine="kernel"),
        replay_many(run, setup, grid, engine="numpy"),
        strict=True,
    ):
        assert k.x2hat.size == samples
        for key in ("x2hat", "theta1", "theta2", "excitation", "residual_counts"):
            assert np.allclose(getattr(k, key), getattr(n, key), rtol=1e-12, atol=1e-15), key
        assert k.horizon_rms_counts == pytest.approx(n.horizon_rms_counts, rel=1e-9, nan_ok=True)
        assert samples > 20 or np.isnan(k.horizon_rms_counts)


def test_tracking_gains_predicted_on_the_identified_plant_track_as_running_them(tmp_path: Path) -> None:
    # the Coulomb plant is eq. (1): once the replay has identified it, the closed loop on the
    # model must track as the emulated drive does, for the run's own gains and for others
    log, measured = emulated_run(tmp_path / "online", "coulomb", 100.0, 100.0, 100.0)
    report = tune(log, None, None, [7.0], None, progress=False, alpha1s=[400.0], alpha2s=[20.0, 100.0])
    tracking = report["tracking"]
    by_gains = {(c["alpha1"], c["alpha2"]): c for c in tracking["candidates"]}
    own = by_gains[(100.0, 100.0)]
    assert own["online"] and tracking["measured_rms_tracking_error"] == pytest.approx(measured, rel=1e-6)
    assert own["rms_tracking_error"] == pytest.approx(measured, rel=0.05)
    for a1, a2 in [(400.0, 20.0), (400.0, 100.0)]:
        _, ran = emulated_run(tmp_path / f"{a1:g}-{a2:g}", "coulomb", 100.0, a1, a2)
        assert by_gains[(a1, a2)]["rms_tracking_error"] == pytest.approx(ran, rel=0.05), (a1, a2)
    best = tracking["recommended"]
    assert best is not None
    assert best["rms_tracking_error"] == min(c["rms_tracking_error"] for c in tracking["candidates"])
    assert best["phase_margin_deg"] >= 45.0


def test_a_model_that_misses_the_run_s_own_tracking_recommends_no_gains(tmp_path: Path) -> None:
    # 20 s of LuGre: the bristles and an estimate still settling are not in eq. (1) and
    # the model predicts the run's own tracking far from what the log measured
    log, _ = emulated_run(tmp_path, "lugre", 20.0, 100.0, 100.0)
    tracking = tune(log, None, None, [7.0], None, progress=False, alpha1s=[400.0])["tracking"]
    assert not 1 / 1.5 <= tracking["predicted_over_measured"] <= 1.5
    assert tracking["recommended"] is None
    assert "not to be trusted" in tracking["why"]


def test_the_identified_plant_steps_eq1_and_the_margin_is_the_bandwidth_rule_s() -> None:
    pytest.importorskip("scipy")
    from scipy.integrate import solve_ivp

    from drive.tuning.predict import IdentifiedPlant, phase_margin_deg
    from drive.tuning.tune import recommend_gains

    plant = IdentifiedPlant(0.4, 1.0, 100.0, 2.0)
    x1, x2 = 0.1, 0.02
    for k in range(200):  # through zero speed, where tanh(100 x2) bends most
        torque = -1.5 + 0.02 * k
        exact = solve_ivp(
            lambda t, s, u=torque: [s[1], u / 2.0 - 0.4 * s[1] - 1.0 * np.tanh(100.0 * s[1])],
            (0.0, 1e-3),
            [x1, x2],
            rtol=1e-12,
            atol=1e-14,
        ).y[:, -1]
        x1, x2 = plant.step(x1, x2, torque, 1e-3)
        assert x1 == pytest.approx(exact[0], abs=1e-10) and x2 == pytest.approx(exact[1], abs=1e-7)
        x1, x2 = float(exact[0]), float(exact[1])
    for delay in (0.0, 500e-6):
        rule = recommend_gains(100.0, delay)
        assert phase_margin_deg(rule["alpha1"], rule["alpha2"], delay) == pytest.approx(
            rule["phase_margin_deg"]
        )


def test_tune_predicts_a_grid_of_tracking_gains_from_the_command_line(logged_run: Path) -> None:
    grid = ("--alpha1", "100", "400", "--alpha2", "50")
    proc = run_cli("-m", "drive", "tune", str(logged_run), *grid, "--json")
    assert proc.returncode == 0, proc.stderr
    tracking = json.loads(proc.stdout)["tracking"]
    pairs = [(c["alpha1"], c["alpha2"], c["online"]) for c in tracking["candidates"]]
    assert pairs == [(100.0, 100.0, True), (100.0, 50.0, False), (400.0, 50.0, False)]  # the run's first
    table = run_cli("-m", "drive", "tune", str(logged_run), *grid)
    assert "tracking gains in closed loop on the identified plant" in table.stdout
    assert "recommended tracking gains: " in table.stdout
    bad = run_cli("-m", "drive", "tune", str(logged_run), "--alpha2", "-3")
    assert bad.returncode == 2 and "--alpha2" in bad.stderr


def test_a_predicted_run_the_controller_stops_is_reported_not_raised() -> None:
    # an unstable identified plant (negative viscous friction) and a torque limit too small
    # to hold it: the controller's divergence guard stops each predicted run
    from drive.core.controller import ControllerConfig
    from drive.core.reference import Chirp
    from drive.tuning.predict import IdentifiedPlant, ModelRun

    model = ModelRun(IdentifiedPlant(-50.0, 0.0, 100.0, 1.0), Chirp(), 3000, (0.0, 0.1), 0, 16)
    (stopped,) = model.predict(ControllerConfig(torque_limit=1.0), [(100.0, 100.0)], (100.0, 100.0), 0.0)
    assert stopped.rms_tracking_error is None and stopped.online
    assert stopped.stopped is not None and "observer diverging" in stopped.stopped


@pytest.mark.parametrize(
    ("scenario", "kinds"),
    [
        ("bad CRC (5 % of feedback)", {"corrupt"}),
        ("reordered (2 %)", {"forged or replayed"}),
        ("second sender, valid E2E (1 s)", {"foreign sender"}),
        ("random flood on the protected ids (1 s)", {"foreign sender"}),
        ("Disable from a third client (1 s)", {"foreign sender"}),
    ],
)
def test_an_attacked_run_is_read_its_attack_counted_by_kind_and_never_used(
    tmp_path: Path, scenario: str, kinds: set[str]
) -> None:
    """``drive tune`` and ``drive report`` refused these logs ("cannot read the log after
    2683 frames: ... two senders", "CRC mismatch", "length 1, expected 8"), and where tune
    read one it said foreign_frames 0 beside the intruder's frames."""
    from scripts.fault_campaign import START_S, run_scenario

    channel = "attacked"  # BLF numbers a channel by its digits, in 16 bits
    row = run_scenario(scenario, 2.0, tmp_path, channel)
    log = tmp_path / f"{channel}.blf"
    codec = Codec()
    ours = {codec.command.frame_id, codec.control.frame_id, *codec.telemetry.ids}
    intruders = sum(1 for m in can.LogReader(str(log)) if m.is_rx and m.arbitration_id in ours)
    run = read_log(log)
    assert kinds <= set(run.untrusted), (run.untrusted, row["reason"])
    assert run.foreign_frames >= intruders  # every frame another sender put on our ids, counted
    if "foreign sender" in kinds:
        assert intruders > 0
    # where it came: at the fault's start or after it, never before
    assert run.untrusted_sample is not None and run.untrusted_sample >= round(START_S * 1000) - 1
    # never used: the samples observed are the drive's own, in order, up to the stop
    assert np.all(np.diff(run.index) > 0)
    proc = run_cli("-m", "drive", "tune", str(log), "--json")
    assert proc.returncode == 0, proc.stderr
    said = json.loads(proc.stdout.strip().splitlines()[-1])
    assert said["untrusted_frames"] == run.untrusted and said["foreign_frames"] == run.foreign_frames
    if scenario.startswith("second sender"):
        shown = run_cli("-m", "drive", "report", str(log))
        assert shown.returncode == 0, shown.stderr
        assert f"drive: {run.refused_line()}" in shown.stdout.splitlines()
        assert "foreign sender" in run.refused_line() and "at drive sample" in run.refused_line()


@pytest.mark.parametrize("engine", ["kernel", "numpy"])
def test_scores_in_blocks_are_the_scores_of_the_whole_grid(
    logged_run: Path, engine: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``drive tune`` scores the grid a block of candidates at a time, each block's series in
    the buffers of the one before: every candidate scores what the whole grid's replay gives
    it, the last block short, a diverging candidate beside converging ones."""
    from drive.tuning import replay as replay_module
    from drive.tuning.tune import online_settings, replay_setup

    if engine == "kernel" and not replay_module.KERNEL_BUILT:
        pytest.skip("the pure build: the C replay is not built (bash .ci/run tests it on the wheel)")
    online = online_settings(logged_run, None)
    run = online.read()
    _, spec = online.axis(None)
    setup = replay_setup(online.settings, spec)
    grid = [(k1, v) for k1 in (0.01, 1.0, 7.0) for v in (20.0, 100.0, 1e6)] + [(30.0, 50.0)]  # 10
    whole = [r.scores(run) for r in replay_module.replay_many(run, setup, grid, engine=engine)]
    monkeypatch.setattr(replay_module, "BLOCK", 4)  # blocks of 4, 4 and 2
    seen: list[float] = []
    blocks = replay_module.score_many(run, setup, grid, seen.append, engine=engine)
    assert json.dumps(blocks) == json.dumps(whole)  # the same floats, to the last digit; NaN as NaN
    finite = [math.isfinite(s["theta1_hat"]) for s in whole]
    assert any(finite) and not all(finite)  # the diverging candidate's NaN among the others
    assert seen and all(a <= b for a, b in itertools.pairwise(seen)) and seen[-1] <= 1.0


def _varied_frames(count: int) -> list[can.Message]:
    """Frames of every kind a log holds: classic and FD (64 bytes, BRS, ESI), 11- and 29-bit,
    remote (a DLC, no data), error frames, received and sent."""
    out = []
    for i in range(count):
        kind = i % 5
        fd = kind == 1
        out.append(
            can.Message(
                timestamp=1_700_000_000.0 + i * 1e-4,
                arbitration_id=(0x1ABCDE00 + i) & 0x1FFFFFFF if kind == 2 else 0x100 + i % 0x600,
                is_extended_id=kind == 2,
                is_remote_frame=kind == 3,
                is_error_frame=kind == 4,
                dlc=4 if kind == 3 else None,
                data=None if kind == 3 else bytes((i + k) & 0xFF for k in range(64 if fd else i % 9)),
                is_fd=fd,
                bitrate_switch=fd and i % 2 == 0,
                error_state_indicator=fd and i % 3 == 0,
                is_rx=i % 7 != 0,
                channel=0,
            )
        )
    return out


def _children() -> set[str] | None:
    """This process's child processes (Linux's /proc), or None where it cannot tell."""
    listing = Path(f"/proc/self/task/{os.getpid()}/children")
    return set(listing.read_text().split()) if listing.exists() else None


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_a_log_parsed_in_a_child_gives_the_frames_of_its_reader(tmp_path: Path, suffix: str) -> None:
    """The records a forked child parses and sends are the reader's frames, id, time, data
    and every flag, across the pipe's writes (many more frames than one write holds), FD,
    extended, remote and error frames too; and they are what this process makes of them."""
    from drive.tuning import logpipe

    path = tmp_path / f"varied{suffix}"
    count = 10 * logpipe.CHUNK + 77
    with can.Logger(str(path)) as writer:
        for msg in _varied_frames(count):
            writer.on_message_received(msg)
    kinds = "is_extended_id is_rx is_remote_frame is_error_frame is_fd bitrate_switch error_state_indicator"
    theirs = [
        (m.timestamp, m.arbitration_id, *(getattr(m, k) for k in kinds.split()), bytes(m.data))
        for m in can.LogReader(str(path))
    ]
    flags = (logpipe.EXTENDED, logpipe.RX, logpipe.REMOTE, logpipe.ERROR_FRAME, logpipe.FD)
    flags += (logpipe.BRS, logpipe.ESI)
    for in_child in (True, False):
        ours = [
            (t, arb, *(bool(kind & f) for f in flags), data)
            for t, arb, kind, data in logpipe.records(can.LogReader(str(path)), in_child=in_child)
        ]
        assert ours == theirs
    assert len(theirs) == count and any(f[6] and len(f[9]) == 64 for f in theirs)  # FD, 64 bytes
    assert any(f[4] for f in theirs) and any(f[2] for f in theirs)  # remote, extended


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_a_log_that_breaks_midway_fails_alike_in_a_child(
    logged_run: Path, tmp_path: Path, suffix: str
) -> None:
    """A log its reader fails on halfway (a corrupt BLF container, an ASC line that is no
    frame) gives the same one-line error after the same frames whether a child parsed it or
    not, and leaves no child process behind."""
    from drive.tuning import logpipe
    from drive.tuning.traffic import read_log

    frames = list(can.LogReader(str(logged_run)))
    path = tmp_path / f"broken{suffix}"
    if suffix == ".blf":
        data = bytearray(logged_run.read_bytes())
        for k in range(len(data) // 2, len(data) // 2 + 64):
            data[k] ^= 0x5A
        path.write_bytes(data)
    else:
        with can.ASCWriter(str(path)) as writer:
            for msg in frames:
                writer.on_message_received(msg)
        lines = path.read_text().splitlines()
        lines.insert(len(lines) // 2, "   1.234567 1  zz1 Rx   d 8 00 11 22 33 44 55 66 77")
        path.write_text("\n".join(lines) + "\n")
    given, before = 0, _children()
    with pytest.raises(Exception) as failure:  # the reader's own failure, in this process
        for _ in can.LogReader(str(path)):
            given += 1
    assert 0 < given < len(frames)
    for in_child in (True, False):
        with pytest.raises(logpipe.ChildReaderError if in_child else type(failure.value)) as caught:
            for _ in logpipe.records(can.LogReader(str(path)), in_child=in_child):
                pass
        assert str(caught.value) == str(failure.value)
    with pytest.raises(ConfigError) as error:  # in a child or not (a thread of another test may run)
        read_log(path, load_settings(str(logged_run.parent / "controller.yaml")))
    assert str(error.value) == f"{path}: cannot read the log after {given} frames: {failure.value}"
    assert _children() in (None, before)


def test_a_consumer_that_stops_early_leaves_no_child(logged_run: Path) -> None:
    """Reading stopped after one frame (a caller's break, an exception) ends the child."""
    from drive.tuning import logpipe

    before = _children()
    if before is None:
        pytest.skip("no /proc children list here")
    frames = logpipe.records(can.LogReader(str(logged_run)), in_child=True)
    assert next(frames)[0] > 0
    assert len(_children() or ()) == len(before) + 1
    frames.close()
    assert _children() == before


def test_ctrl_c_is_the_parents_the_child_parses_on(tmp_path: Path) -> None:
    """The terminal's Ctrl-C reaches the whole process group: the child ignores it (the
    parent stops and ends it), so a child that got one mid-log still gives every frame."""
    import signal

    from drive.tuning import logpipe

    before = _children()
    if before is None:
        pytest.skip("no /proc children list here")
    path = tmp_path / "long.blf"
    count = 2 * logpipe.PIPE // logpipe.RECORD.size  # twice what the pipe holds: the child waits
    with can.Logger(str(path)) as writer:
        for msg in _varied_frames(count):
            writer.on_message_received(msg)
    frames = logpipe.records(can.LogReader(str(path)), in_child=True)
    first = next(frames)
    (child,) = (_children() or set()) - before
    assert Path(f"/proc/{child}/stat").read_text().split()[2] != "Z"  # still parsing, not done
    os.kill(int(child), signal.SIGINT)
    rest = list(frames)
    assert [first, *rest] == list(logpipe.records(can.LogReader(str(path)), in_child=False))
    assert len(rest) == count - 1 and _children() == before


def test_ctrl_c_during_tune_is_one_line_and_130(
    logged_run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C while ``drive tune`` reads or replays (no drive is commanded): the shell's
    130 and one line saying so, no traceback."""
    import drive.cli
    from drive.tuning import tune as tune_module

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_module, "tune", interrupted)
    assert drive.cli.main(["tune", str(logged_run), "--json"]) == 130
    err = capsys.readouterr().err
    assert err == "drive tune: stopped by SIGINT\n"


def test_the_settle_time_counts_from_the_log_s_start_not_the_drive_s_clock() -> None:
    """A log that begins 13 s into the drive's clock (commissioning ran first), whose estimates
    leave the band last at 15.5 s: they settled 2.5 s into the log."""
    from drive.tuning.replay import ReplayResult

    t = 13.0 + 1e-3 * np.arange(20_000)
    theta = np.where(t < 15.5, 0.0, 1.0)
    result = ReplayResult(1.0, 100.0, t, t, theta, 2 * theta, t, t)
    assert result.settle_time() == pytest.approx(2.5, abs=2e-3)
