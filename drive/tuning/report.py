"""``drive report RUN_DIR``: PNG plots of a run, from its traffic log alone.

The reference is rebuilt from the telemetry (``r = y + e``, the controller's tracking
error being ``r - y``), the speed estimate and parameters from the telemetry, the truth
from the emulator's truth frames where the log has them, the loop timing from the log's
timestamps (feedback received to command sent, as the controller logged them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from drive.configfile import load_yaml
from drive.core.encoder import quantum
from drive.errors import ConfigError
from drive.plotting import pyplot
from drive.protocol.codec import DEFAULT_DBC, Codec
from drive.tuning.traffic import LoggedRun, read_log

LOG_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", ".mf4")


def find_log(run_dir: Path) -> Path:
    summary = run_dir / "summary.json"
    if summary.exists():
        logged = json.loads(summary.read_text()).get("log_file")
        if logged and Path(logged).exists():
            return Path(logged)
    for suffix in LOG_SUFFIXES:
        found = sorted(run_dir.glob(f"*{suffix}"))
        if found:
            return found[0]
    raise ConfigError(f"{run_dir}: no traffic log ({', '.join(LOG_SUFFIXES)}) in the run folder")


def run_settings(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "controller.yaml"
    return load_yaml(path) if path.exists() else {}


def make_report(run_dir: Path, dbc: str | Path | None = None) -> list[Path]:
    """Write the plots into ``run_dir`` (or the folder of the log given) and return their paths."""
    if run_dir.is_file():
        run_dir = run_dir.parent
    elif not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: no such run folder or log")
    plt = pyplot()
    settings = run_settings(run_dir)
    codec = Codec(dbc or settings.get("dbc") or DEFAULT_DBC)
    run = read_log(find_log(run_dir), codec)
    dt = 1.0 / float(settings.get("rate_hz", 1000.0))
    y = run.counts * quantum(int(settings.get("encoder_bits", 16)))
    t = run.index * dt
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = run_dir / name
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)

    tel = run.telemetry
    tt = tel["tick"] * dt
    pos = np.clip(np.searchsorted(run.index, tel["tick"]), 0, max(run.samples - 1, 0))
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(tt, y[pos] + tel["error"], "k-", lw=0.8, label="reference r")
    ax[0].plot(t, y, "--", lw=0.8, label="position y")
    ax[0].set_ylabel("rad")
    ax[0].legend(loc="upper right")
    ax[1].plot(tt, tel["error"], lw=0.8)
    ax[1].set_ylabel("tracking error r - y [rad]")
    ax[1].set_xlabel("t [s]")
    save(fig, "tracking.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(tt, tel["speed"], lw=0.8, label="x2hat (telemetry)")
    if run.truth_index.size:
        ax.plot(run.truth_index * dt, run.truth_speed, "--", lw=0.8, label="true speed (emulator)")
    ax.set_ylabel("rad/s")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper right")
    save(fig, "speed.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(tt, tel["theta1"], label="theta1_hat (viscous) [1/s]")
    ax.plot(tt, tel["theta2"], label="theta2_hat (Coulomb) [rad/s^2]")
    ax.set_title("friction estimates (per unit inertia), from telemetry")
    ax.set_ylabel("estimate")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper right")
    save(fig, "estimates.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, run.torque, lw=0.6)
    clip_to_bulk(ax, run.torque)
    ax.set_title("torque command answering each sample")
    ax.set_ylabel("torque command [N m]")
    ax.set_xlabel("t [s]")
    save(fig, "torque.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(tt, tel["level"])
    ax.set_ylabel("excitation: lambda_min of windowed phi phi^T")
    ax.set_xlabel("t [s]")
    save(fig, "excitation.png")

    save(*_timing_figure(plt, run, dt * 1e6), "timing.png")
    return paths


def clip_to_bulk(ax: Any, values: np.ndarray) -> None:
    """Limit the y axis to the bulk of ``values`` (0.5 to 99.5 %, with a margin), so that a
    few large ones (the paper's first command) do not flatten the rest; the clipped
    samples are marked on the edge and counted in the legend."""
    finite = values[np.isfinite(values)]
    if finite.size < 10:
        return
    low, high = np.percentile(finite, [0.5, 99.5])
    margin = 0.1 * (high - low) or 1.0
    low, high = low - margin, high + margin
    if finite.min() >= low and finite.max() <= high:
        return
    ax.set_ylim(low, high)
    outside = np.flatnonzero((values < low) | (values > high))
    ax.plot(
        ax.lines[0].get_xdata()[outside],
        np.clip(values[outside], low, high),
        "rv",
        ms=4,
        label=f"{outside.size} samples beyond the axis (max |x| {np.max(np.abs(finite)):.3g})",
    )
    ax.legend(loc="upper right")


def _timing_figure(plt: Any, run: LoggedRun, period_us: float) -> tuple[Any]:
    latency = (run.command_time - run.feedback_time) * 1e6
    latency = latency[np.isfinite(latency)]
    intervals = np.diff(run.feedback_time) * 1e6
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].hist(latency, bins=60)
    ax[0].axvline(period_us, color="r", ls="--", lw=1, label=f"deadline: one period, {period_us:g} us")
    ax[0].set_xlabel("feedback to command [us] (log timestamps)")
    ax[0].set_ylabel("samples (log scale)")
    ax[0].set_yscale("log")
    ax[0].legend(loc="upper right")
    ax[1].hist(intervals, bins=60)
    ax[1].axvline(period_us, color="r", ls="--", lw=1, label=f"period, {period_us:g} us")
    ax[1].set_xlabel("feedback interval [us]")
    ax[1].set_ylabel("samples (log scale)")
    ax[1].set_yscale("log")
    ax[1].legend(loc="upper right")
    fig.suptitle("loop timing, from the log's timestamps")
    return (fig,)
