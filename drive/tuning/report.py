"""``drive report RUN_DIR``: PNG plots of a run, from its traffic log and its settings.

Where the log holds the built-in telemetry, the reference is rebuilt from it (``r = y +
e``, the controller's tracking error being ``r - y``) and so are the speed estimate and
the parameters.  Else (ODrive and CiA 402 runs, whose bus carries no telemetry) the
observer is replayed over the log with the run's own gains, which reproduces the
controller's estimates, and the reference is the settings' at each drive sample.  The
truth comes from the emulator's truth frames where the log has them, the loop timing from
the log's timestamps (feedback received to command sent, as the controller logged them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drive.errors import ConfigError
from drive.plotting import pyplot
from drive.settings.controller import AxisSettings, DriveSettings
from drive.settings.yamlfile import load_yaml
from drive.tuning.replay import replay
from drive.tuning.traffic import LoggedRun, find_log
from drive.tuning.tune import online_settings, replay_setup


def _context(run_dir: Path, profile: str, k1: float, vartheta: float, axis: str) -> tuple[str, bool, str]:
    """The title every plot carries (run, profile, k1, mode), whether the run was in
    lockstep, and what ended it (from summary.json, "" if unknown)."""
    emulator = run_dir / "emulator.yaml"
    lockstep = emulator.exists() and load_yaml(emulator).get("mode") == "lockstep"
    title = (
        f"{run_dir.name}: {profile} drive{axis}, k1 = {k1:g}, "
        f"vartheta = {vartheta:g}, {'lockstep' if lockstep else 'real time'}"
    )
    ended = ""
    summary = run_dir / "summary.json"
    if summary.exists():
        said = json.loads(summary.read_text())
        ended = str(said.get("error") or said.get("stop_reason") or "")
    return title, lockstep, ended


@dataclass
class _Sheets:
    """Where the figures of one report go, and what each carries: the title, and the end
    of the run with what ended it, marked on every panel over time."""

    plt: Any
    run_dir: Path
    title: str
    ended: str
    t_end: float
    attack: tuple[float, str] | None = None  # where the first frame the checks refused came, and it
    paths: list[Path] = field(default_factory=list)

    def save(self, fig: Any, name: str, what: str) -> None:
        fig.suptitle(f"{what}\n{self.title}", fontsize=10)
        fig.tight_layout()
        path = self.run_dir / name
        fig.savefig(path, dpi=100)
        self.plt.close(fig)
        self.paths.append(path)

    def mark_stop(self, ax: Any) -> None:
        if self.attack is not None:
            t, what = self.attack
            short = what if len(what) <= 70 else what[:67] + "..."
            ax.axvline(t, color="m", ls="--", lw=1, label=f"first refused: {short}")
        if self.ended:
            short = self.ended if len(self.ended) <= 70 else self.ended[:67] + "..."
            ax.axvline(self.t_end, color="r", ls=":", lw=1, label=f"end: {short}")

    def over_time(self, ax: Any, ylabel: str, legend: str = "upper right") -> None:
        """The labels, the end of the run and the legend of a panel over time."""
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t [s]")
        self.mark_stop(ax)
        ax.legend(loc=legend, fontsize=8)


def _estimates(run: LoggedRun, settings: DriveSettings, spec: AxisSettings) -> tuple[dict[str, Any], str]:
    """The controller's estimates and tracking error at its samples, from its telemetry
    where the log holds it, else replayed with the run's own gains; and which it is."""
    tel = run.telemetry
    if tel and tel["tick"].size:
        return tel, "telemetry"
    c = spec.controller
    dt = settings.dt
    result = replay(run, replay_setup(settings, spec), c.k1, c.vartheta)
    reference = settings.make_reference(spec.reference)
    r = np.asarray([reference((i - run.index[0]) * dt)[0] for i in run.index])
    series = {
        "tick": run.index,
        "speed": result.x2hat,
        "theta1": result.theta1,
        "theta2": result.theta2,
        "level": result.excitation,
        "error": r - run.position,
    }
    return series, "replayed with the run's gains"


def make_report(
    run_dir: Path, dbc: str | Path | None = None, axis: str | None = None, notes: list[str] | None = None
) -> list[Path]:
    """Write the plots of ``axis`` (default: the first) into ``run_dir`` (or the folder of
    the log given) and return their paths; ``notes`` gets what the log holds that the
    loop's checks refused (an attack's frames) and what ended the run, as lines."""
    if run_dir.is_file():
        log: Path | None = run_dir
        run_dir = run_dir.parent
    elif not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: no such run folder or log")
    else:
        log = None
    plt = pyplot()
    online = online_settings(log or find_log(run_dir), None, None if dbc is None else str(dbc), axis)
    settings = online.settings
    name, spec = online.axis(axis)
    run = online.read(name)
    dt = settings.dt
    t = run.index * dt
    c = spec.controller
    which = f" {name}" if len(settings.axis_list()) > 1 else ""
    title, lockstep, ended = _context(run_dir, settings.profile, c.k1, c.vartheta, which)
    sheets = _Sheets(plt, run_dir, title, ended, float(t[-1]) if t.size else 0.0)
    if run.first_untrusted:
        at = run.untrusted_sample if run.untrusted_sample is not None else int(run.index[0])
        sheets.attack = (at * dt, run.first_untrusted)
    if notes is not None:
        notes += [line for line in (run.refused_line(), f"the run ended: {ended}" if ended else "") if line]
    tel, source = _estimates(run, settings, spec)
    _tracking(sheets, run, tel, dt)
    _speed(sheets, run, tel, dt, source)
    _friction(sheets, tel, dt, source)
    _torque(sheets, run, dt)
    _excitation(sheets, tel, dt, c.k1, c.vartheta)
    sheets.save(
        _timing_figure(plt, run, dt * 1e6, lockstep), "timing.png", "loop timing, from the log's timestamps"
    )
    return sheets.paths


def _tracking(sheets: _Sheets, run: LoggedRun, tel: dict[str, Any], dt: float) -> None:
    y, t, tt = run.position, run.index * dt, tel["tick"] * dt
    pos = np.clip(np.searchsorted(run.index, tel["tick"]), 0, max(run.samples - 1, 0))
    fig, ax = sheets.plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(tt, y[pos] + tel["error"], "k-", lw=0.8, label="reference r")
    ax[0].plot(t, y, "--", lw=0.8, label="position y")
    ax[0].set_ylabel("rad")
    sheets.mark_stop(ax[0])
    ax[0].legend(loc="upper right", fontsize=8)
    error = np.abs(tel["error"])
    ax[1].semilogy(tt, np.maximum(error, 1e-12), lw=0.6)  # the steady state is orders below the start
    ax[1].set_ylabel("|r - y| [rad], log scale")
    ax[1].set_xlabel("t [s]")
    sheets.save(fig, "tracking.png", "tracking: reference, position and the error")


def _speed(sheets: _Sheets, run: LoggedRun, tel: dict[str, Any], dt: float, source: str) -> None:
    fig, ax = sheets.plt.subplots(figsize=(9, 4))
    ax.plot(tel["tick"] * dt, tel["speed"], lw=0.8, label=f"x2hat, estimated ({source})")
    truth = run.truth_index.size > 0
    if truth:
        ax.plot(
            run.truth_index * dt, run.truth_speed, "--", lw=0.8, label="true speed (emulator's truth frames)"
        )
    if run.drive_index.size:  # MIT mode's reply, moteus's velocity register: not the law's
        ax.plot(
            run.drive_index * dt,
            run.drive_speed,
            ":",
            lw=0.8,
            label="the drive's own speed (not used by the law)",
        )
    sheets.over_time(ax, "rad/s")
    sheets.save(fig, "speed.png", "speed: the observer's estimate" + (" against the truth" if truth else ""))


def _friction(sheets: _Sheets, tel: dict[str, Any], dt: float, source: str) -> None:
    fig, ax = sheets.plt.subplots(figsize=(9, 4))
    tt = tel["tick"] * dt
    ax.plot(tt, tel["theta1"], label="theta1_hat (viscous) [1/s]")
    ax.plot(tt, tel["theta2"], label="theta2_hat (Coulomb) [rad/s^2]")
    sheets.over_time(ax, "estimate, per unit inertia")
    sheets.save(fig, "estimates.png", f"friction estimates ({source})")


def _torque(sheets: _Sheets, run: LoggedRun, dt: float) -> None:
    fig, ax = sheets.plt.subplots(figsize=(9, 4))
    t = run.index * dt
    ax.plot(t, run.torque, color="0.6", lw=2.0, label="commanded")
    held = np.where(run.samples_since > 0, run.torque_sum / np.maximum(run.samples_since, 1), np.nan)
    ax.plot(t, held, "k--", lw=0.6, label="applied, as the drive reported (mean over the samples)")
    clip_to_bulk(ax, run.torque, "N m")
    sheets.over_time(ax, "torque [N m]")
    sheets.save(fig, "torque.png", "torque: the command answering each sample, and what the drive applied")


def _excitation(sheets: _Sheets, tel: dict[str, Any], dt: float, k1: float, vartheta: float) -> None:
    fig, ax = sheets.plt.subplots(figsize=(9, 4.6))
    ax.semilogy(tel["tick"] * dt, np.maximum(tel["level"], 1e-12), lw=0.8, label="lambda_min(M)")
    ax.axhline(k1 / vartheta, color="r", ls="--", lw=1, label=f"k1 / vartheta = {k1 / vartheta:.3g}")
    sheets.over_time(ax, "lambda_min(M), log scale", legend="lower right")
    sheets.save(
        fig,
        "excitation.png",
        "excitation: M = integral of phi phi^T over the last 2 s, phi = (x2hat, tanh(vartheta x2hat))\n"
        "above k1 / vartheta the friction errors shrink about e-fold a window\n"
        "(theta~' ~ -(vartheta / k1) phi phi^T theta~ once the speed error has settled)",
    )


def clip_to_bulk(ax: Any, values: np.ndarray, unit: str = "") -> None:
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
    largest = f"{np.max(np.abs(finite)):.3g}" + (f" {unit}" if unit else "")
    ax.plot(
        ax.lines[0].get_xdata()[outside],
        np.clip(values[outside], low, high),
        "rv",
        ms=4,
        label=f"{outside.size} samples beyond the axis, shown on its edge (largest |value| {largest})",
    )


def _timing_figure(plt: Any, run: LoggedRun, period_us: float, lockstep: bool) -> Any:
    """Feedback to command, and the feedback's intervals.  In lockstep the drive waits for
    each command, so a period is no deadline there, and no line says it is."""
    latency = (run.command_time - run.feedback_time) * 1e6
    latency = latency[np.isfinite(latency)]
    intervals = np.diff(run.feedback_time) * 1e6
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].hist(latency, bins=60)
    ax[0].set_xlabel("feedback to command [us] (log timestamps)")
    ax[0].set_ylabel("samples (log scale)")
    ax[0].set_yscale("log")
    ax[1].hist(intervals, bins=60)
    ax[1].set_xlabel("feedback interval [us]")
    ax[1].set_ylabel("samples (log scale)")
    ax[1].set_yscale("log")
    if lockstep:
        ax[1].set_title(
            "lockstep: the drive steps on each command, at the pace of the two programs", fontsize=8
        )
    else:
        ax[0].axvline(period_us, color="r", ls="--", lw=1, label=f"deadline: one period, {period_us:g} us")
        ax[1].axvline(period_us, color="r", ls="--", lw=1, label=f"period, {period_us:g} us")
        ax[0].legend(loc="upper right", fontsize=8)
        ax[1].legend(loc="upper right", fontsize=8)
    return fig
