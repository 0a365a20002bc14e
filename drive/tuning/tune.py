"""``drive tune LOG``: replay a logged run with candidate gains and recommend one."""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from drive.core.observer import ObserverParams
from drive.core.timeline import NO_COMMAND
from drive.errors import ConfigError
from drive.runtime.record import RunRecord, read_record, record_path
from drive.settings.buses import axis_name, bus_named, buses_of, several_buses
from drive.settings.controller import AxisSettings, DriveSettings, load_settings
from drive.tuning.predict import TAIL, IdentifiedPlant, ModelRun, initial_speed
from drive.tuning.replay import (
    ReplayResult,
    ReplaySetup,
    recommend,
    replay,
    score_many,
    stderr_progress,
    telemetry_mismatch,
)
from drive.tuning.traffic import LoggedRun, find_log, read_log

NO_SETTINGS = "defaults (no run record or controller.yaml beside the log)"


@dataclass
class OnlineRun:
    """A log and what its run was: the settings, where they came from, and the run record
    (rated torques, final estimates) if one is beside the log."""

    log: Path
    settings: DriveSettings
    source: str
    record: RunRecord | None = None
    dbc: str | None = None  # the built-in DBC asked for on the command line
    # a run on several buses: the bus of the axis read (its name, its place: the log's channel)
    bus: str = ""
    channel: int | None = None

    def read(self, axis: str | None = None) -> LoggedRun:
        s = replace(self.settings, dbc=self.dbc) if self.dbc else self.settings
        rated = self.record.rated_torque if self.record is not None else {}
        if self.bus:  # the record and the messages name it by its bus; the bus's settings, alone
            rated = {k.removeprefix(f"{self.bus}."): v for k, v in rated.items()}
        inner = axis
        if self.bus and axis is not None:  # its bus's own name of it (axis0 where it is the one)
            own = {axis_name(s, a.node_id, self.bus): s.axis_name(a.node_id) for a in s.axis_list()}
            inner = own.get(axis, axis)
        return read_log(self.log, s, inner, rated, self.channel)

    def axis(self, name: str | None) -> tuple[str, AxisSettings]:
        """The axis ``name`` (default: the first) and its settings (on several buses, named
        by its bus: ``left.node1``)."""
        s = self.settings
        specs = {axis_name(s, a.node_id, self.bus): a for a in s.axis_list()}
        if name is None:
            name = next(iter(specs))
        if name not in specs:
            raise ConfigError(f"{self.log}: no axis {name!r} in the run; expected one of {', '.join(specs)}")
        return name, specs[name]

    def final(self, name: str) -> dict[str, Any] | None:
        """The run's own final estimates of axis ``name``, where its record holds them."""
        if self.record is None:
            return None
        return self.record.estimates.get(name)


def replay_setup(settings: DriveSettings, spec: AxisSettings) -> ReplaySetup:
    """What the online controller of the axis ``spec`` was, besides its gains."""
    c = settings.controller_config(controller=spec.controller)  # as the controller took it
    return ReplaySetup(
        dt=c.dt,
        encoder_bits=settings.encoder_bits,
        position_step=settings.position_step,
        inertia=c.inertia,
        initial=c.initial,
        initial_estimates=c.initial_estimates,
        excitation_window=c.excitation_window,
        count_cell=c.position_quantum is not None,
        terms=c.terms,
        input_scale=c.torque_limit / c.inertia,
    )


def online_settings(
    log: Path, config: str | DriveSettings | None, dbc: str | None = None, axis: str | None = None
) -> OnlineRun:
    """The settings the run was made with: ``config``, else its run record beside the log,
    else ``controller.yaml`` beside it, else the defaults (said so: :data:`NO_SETTINGS`).
    A run on several buses (``buses:``): the settings of the bus of ``axis`` (its name's
    first part; default: the first bus)."""
    record = read_record(log)
    plans, where = None, ""
    if isinstance(config, str):
        plans, where = several_buses(config, {}), config
    elif config is None and record is not None and "buses" in record.settings:
        where = str(record_path(log))
        plans = buses_of(record.settings, where)
    if plans:
        i = bus_named(plans, axis)
        if i is None:
            raise ConfigError(
                f"{log}: no bus {str(axis).split('.', 1)[0]!r} in the run's buses; expected an axis of "
                + ", ".join(p.name for p in plans)
            )
        return OnlineRun(log, plans[i].settings, where, record, dbc, plans[i].name, i)
    if isinstance(config, DriveSettings):
        return OnlineRun(log, config, "settings", record, dbc)
    if config is not None:
        return OnlineRun(log, load_settings(config), config, record, dbc)
    if record is not None:
        where = str(record_path(log))
        return OnlineRun(log, load_settings(None, record.settings, overrides_where=where), where, record, dbc)
    beside = log.parent / "controller.yaml"
    if beside.exists():
        return OnlineRun(log, load_settings(beside), str(beside), None, dbc)
    return OnlineRun(log, load_settings(None), NO_SETTINGS, None, dbc)


TRUST_RATIO = 1.5  # the model's prediction of the run's own tracking against the log's, at most
CROSSOVER = math.sqrt(2.0 + math.sqrt(5.0))  # crossover / pole of (2w s + w^2) / s^2
MARGIN_DEG = 45.0  # phase margin kept against the measured delay


def recommend_gains(bandwidth: float, delay_s: float) -> dict[str, Any]:
    """Tracking gains for a double pole at ``-w`` (``alpha1 = w^2``, ``alpha2 = 2 w``), ``w``
    the bandwidth asked, lowered where the loop's delay would leave less than
    ``MARGIN_DEG`` of phase margin, with the reasoning as a sentence."""
    free = math.degrees(math.atan(2.0 * CROSSOVER))  # the margin with no delay: 76.3 degrees
    ceiling = math.radians(free - MARGIN_DEG) / (CROSSOVER * delay_s) if delay_s > 0 else math.inf
    w = min(bandwidth, ceiling)
    margin = free - math.degrees(CROSSOVER * w * delay_s)
    why = (
        f"a double pole at -w gives alpha1 = w^2, alpha2 = 2 w; the error loop (2 w s + w^2) / s^2 "
        f"crosses over at {CROSSOVER:.2f} w with {free:.1f} degrees of phase margin, and the delay "
        f"tau = {delay_s * 1e6:.0f} us (feedback to command in the log, p99, and half a sample of "
        "hold), takes "
        f"{CROSSOVER:.2f} w tau of it; "
    )
    if w < bandwidth:
        left = free - math.degrees(CROSSOVER * bandwidth * delay_s)
        why += (
            f"{bandwidth:g} rad/s would leave {left:.1f} degrees, so w = {w:.4g} rad/s keeps {MARGIN_DEG:g}"
        )
    else:
        why += f"at w = {w:g} rad/s {margin:.1f} degrees remain (at least {MARGIN_DEG:g} kept)"
    return {
        "bandwidth_asked": bandwidth,
        "bandwidth": w,
        "alpha1": w * w,
        "alpha2": 2.0 * w,
        "delay_s": delay_s,
        "phase_margin_deg": margin,
        "why": why + ".",
    }


def score_grid(
    run: LoggedRun,
    setup: ReplaySetup,
    grid: list[tuple[float, float]],
    online_pair: tuple[float, float] | None,
    progress: bool,
) -> tuple[dict[tuple[float, float], dict[str, Any]], ReplayResult | None]:
    """The scores of each (k1, vartheta) of ``grid`` replayed on ``run``, and the replay of
    the run's own gains (through the controller's own expressions: the exact check), where
    they are in the grid; the rest in one vectorised pass."""
    others = [g for g in grid if g != online_pair]
    show = stderr_progress(f"replay of {len(grid)} candidates") if progress else None
    scores = dict(zip(others, score_many(run, setup, others, show), strict=True))
    online = None
    if online_pair in grid:
        online = replay(run, setup, *online_pair)
        scores[online_pair] = online.scores(run)
    if show is not None:
        print(file=sys.stderr)
    return scores, online


def replayed_terms(setup: ReplaySetup, result: ReplayResult) -> dict[str, float] | None:
    """The position terms' final estimates of a replay, by name, in N m (the torque gain:
    the ratio the axis applies), as the run's summary gives them."""
    if setup.terms is None or result.terms is None:
        return None
    return setup.terms.said([float(v) for v in result.terms[-1]], setup.inertia)


def loop_delay(run: LoggedRun, dt: float) -> tuple[float, int | None]:
    """The loop's delay as the log shows it, s (feedback to command, p99, and half a sample
    of hold; at least the drive's own lateness), and that lateness in samples where the
    drive reports it (the median age of the commands it applied)."""
    latency = run.command_time - run.feedback_time
    latency = latency[np.isfinite(latency) & (latency >= 0)]
    delay = (float(np.percentile(latency, 99)) if latency.size else 0.0) + 0.5 * dt
    ages = run.applied_age[(run.applied_age >= 0) & (run.applied_age < NO_COMMAND)]
    late = int(np.median(ages)) if ages.size else None  # samples after the one it answers
    if late is not None:  # a command taken at a sample boundary is held from there on
        delay = max(delay, (late + 0.5) * dt)
    return delay, late


def tune(
    log: Path,
    dbc: str | None,
    config: str | None,
    k1s: list[float] | None,
    varthetas: list[float] | None,
    progress: bool = True,
    bandwidth: float | None = None,
    axis: str | None = None,
    alpha1s: list[float] | None = None,
    alpha2s: list[float] | None = None,
) -> dict[str, Any]:
    """``drive tune``'s report on ``log`` (a traffic log, or a run folder holding one):
    every (k1, vartheta) candidate replayed and scored, the one recommended and why, and,
    where asked, tracking gains for a ``bandwidth`` and predicted tracking for ``alpha1s`` x
    ``alpha2s``."""
    if log.is_dir():  # a run folder: its traffic log
        log = find_log(log)
    online = online_settings(log, config, dbc, axis)
    settings, source = online.settings, online.source
    name, spec = online.axis(axis)
    run = online.read(name)
    c = spec.controller
    setup = replay_setup(settings, spec)
    known = source != NO_SETTINGS  # else the run's own gains are not known: none is "online"
    k1s = sorted(set(k1s or [1.0, 3.0, 7.0, *([c.k1] if known else [])]))
    varthetas = sorted(set(varthetas or [c.vartheta]))
    grid = list(itertools.product(k1s, varthetas))
    online_pair = (c.k1, c.vartheta) if known else None
    by_pair, replayed = score_grid(run, setup, grid, online_pair, progress)
    scores = []
    for pair in grid:
        s = by_pair[pair]
        s["online"] = pair == online_pair
        s["telemetry_max_rel_error"] = None
        s["final_max_rel_error"] = None
        s["terms"] = None
        if s["online"] and replayed is not None:
            s["telemetry_max_rel_error"] = telemetry_mismatch(run, replayed)
            final = online.final(name)
            s["final_max_rel_error"] = final_mismatch(final, replayed) if final else None
            s["terms"] = replayed_terms(setup, replayed)
        scores.append(s)
    best, why = recommend(scores)
    delay, late = loop_delay(run, settings.dt)
    gains = None if bandwidth is None else recommend_gains(bandwidth, delay)
    tracking = None
    if alpha1s or alpha2s:
        pairs = list(itertools.product(alpha1s or [c.alpha1], alpha2s or [c.alpha2]))
        if gains is not None:
            pairs.append((gains["alpha1"], gains["alpha2"]))
        tracking = predict_tracking(run, settings, spec, best, pairs, late, delay, progress, known)
    warning = None
    if not known:
        warning = (
            f"{log}: no run record or controller.yaml beside the log and no --config: the run's "
            "gains, encoder and rate are taken as the defaults, and no candidate is compared with "
            "the logged telemetry as the online one"
        )
    return {
        "log": str(log),
        "settings": source,
        "profile": settings.profile,
        "axis": name,
        "axes": [settings.axis_name(a.node_id) for a in settings.axis_list()],
        "warning": warning,
        **log_counts(run),
        "candidates": scores,
        "recommended": {"k1": best["k1"], "vartheta": best["vartheta"], "why": why},
        "gains": gains,
        "tracking": tracking,
    }


def log_counts(run: LoggedRun) -> dict[str, Any]:
    """What the log held and what of it the loop's checks refused, as tune reports it."""
    return {
        "frames": run.frames,
        "samples": run.samples,
        "invalid_frames": run.invalid_frames,
        "feedback_gaps": run.feedback_gaps,
        "command_gaps": run.command_gaps,
        "unanswered_samples": run.unanswered,
        "repeated_frames": run.repeated_frames,
        "foreign_frames": run.foreign_frames,
        "extended_frames": run.extended_frames,
        "untrusted_frames": run.untrusted,  # by kind: forged or replayed, repeated, corrupt, foreign sender
        "first_untrusted": run.first_untrusted or None,
        "first_untrusted_sample": run.untrusted_sample,
        "refused": run.refused_line() or None,
        "torque_inferred_samples": run.inferred,
        "truth_frames": int(run.truth_index.size),
    }


def predict_tracking(
    run: LoggedRun,
    settings: DriveSettings,
    spec: AxisSettings,
    best: dict[str, Any],
    pairs: list[tuple[float, float]],
    late: int | None,
    delay_s: float,
    progress: bool,
    known: bool,
) -> dict[str, Any]:
    """Each pair of tracking gains in closed loop on the plant the recommended candidate
    identified (:mod:`drive.tuning.predict`), the run's own gains first, beside the
    tracking the log measured; the best pair whose phase margin holds."""
    config = settings.controller_config(controller=spec.controller)
    config = replace(config, observer=ObserverParams(k1=best["k1"], vartheta=best["vartheta"]))
    plant = IdentifiedPlant(best["theta1_hat"], best["theta2_hat"], best["vartheta"], config.inertia)
    reference = settings.make_reference(spec.reference)
    samples = int(run.index[-1] - run.index[0]) + 1
    online = (config.gains.alpha1, config.gains.alpha2) if known else None  # from poles, if given so
    ordered = list(dict.fromkeys([*([online] if online else []), *pairs]))
    show = stderr_progress(f"closed loop of {len(ordered)} gain pairs") if progress else None
    # where the run started: its first position, and the speed the next ones say it had
    speed = initial_speed(plant, run.position, run.torque_sum, run.samples_since, settings.dt)
    start = (float(run.position[0]), speed)
    model = ModelRun(plant, reference, samples, start, late or 0, settings.encoder_bits)
    predicted = model.predict(config, ordered, online, delay_s, show)
    if show is not None:
        print(file=sys.stderr)
    # what the run's own gains did: r - y at each observed sample, over the same tail
    t = (run.index - run.index[0]) * settings.dt
    error = np.array([reference(float(x))[0] for x in t]) - run.position
    tail = error[t >= (1.0 - TAIL) * t[-1]]
    measured = float(np.sqrt(np.mean(tail * tail))) if tail.size else math.nan
    own = next((p for p in predicted if p.online), None)
    own_rms = None if own is None else own.rms_tracking_error
    ratio = own_rms / measured if own_rms is not None and measured > 0 else None
    trusted = ratio is not None and 1.0 / TRUST_RATIO <= ratio <= TRUST_RATIO
    # the pairs that keep their margin and whose predicted run was not stopped, best first
    ranked = sorted(
        (p.rms_tracking_error, i)
        for i, p in enumerate(predicted)
        if p.rms_tracking_error is not None and p.phase_margin_deg >= MARGIN_DEG
    )
    chosen = predicted[ranked[0][1]] if ranked and trusted else None
    margin = f"{MARGIN_DEG:g} degrees of phase margin against the delay ({delay_s * 1e6:.0f} us)"
    if not trusted:
        why = (
            "none: the run's own gains are not among the pairs (their settings are not known), or "
            "their predicted run stopped, so the model is untested"
            if ratio is None
            else f"none: the model predicts the run's own tracking {ratio:.2g} times what the log "
            f"measured (more than {TRUST_RATIO:g} either way): it leaves out what limits this plant's "
            "tracking (friction dynamics eq. 1 does not have, say), and its ranking is not to be trusted"
        )
    elif chosen is None:
        why = f"none: no pair keeps {margin}: lower the gains"
    else:
        why = (
            f"the smallest predicted RMS tracking error among the pairs that keep {margin}; the "
            f"model predicts the run's own tracking {ratio:.2f} times what the log measured"
        )
    return {
        "model": {
            "theta1": plant.theta1,
            "theta2": plant.theta2,
            "vartheta": plant.vartheta,
            "inertia": plant.inertia,
            "observer_k1": best["k1"],
            "samples": samples,
            "start_speed": speed,
            "applied_late_samples": late or 0,
            "delay_s": delay_s,
        },
        "measured_rms_tracking_error": measured,
        "predicted_over_measured": ratio,
        "candidates": [p.as_dict() for p in predicted],
        "recommended": None if chosen is None else chosen.as_dict(),
        "why": why,
    }


def final_mismatch(final: dict[str, Any], result: ReplayResult) -> float:
    """Largest relative difference between the run's own final estimates (its record) and
    the replay's last."""
    worst = 0.0
    replayed = {"x2hat": result.x2hat, "theta1_hat": result.theta1, "theta2_hat": result.theta2}
    for key, series in replayed.items():
        logged = float(final[key])
        last = float(series[-1])
        worst = max(worst, abs(logged - last) / max(abs(last), 1e-3))
    return worst


def _row(cells: tuple[str, ...]) -> None:
    print(" | ".join(f"{c:>12}" for c in cells))


def print_table(report: dict[str, Any]) -> None:
    several = len(report.get("axes", [])) > 1
    axis = f" axis {report['axis']} of {', '.join(report['axes'])} (--axis to choose);" if several else ""
    print(
        f"{report['log']}: {report['profile']} drive;{axis} {report['frames']} frames, "
        f"{report['samples']} samples; {report['feedback_gaps']} drive samples without a position, "
        f"{report['command_gaps']} commands missing (counter gaps), {report['invalid_frames']} "
        f"invalid, {report['unanswered_samples']} samples without a command; settings from "
        f"{report['settings']}"
    )
    if report.get("refused"):
        print(report["refused"])
    horizon = report["candidates"][0]["horizon_samples"]
    head = (
        "k1",
        "vartheta",
        "th1hat",
        "th2hat",
        "settle s",
        "resid 1",
        f"resid {horizon}",
        "excitation",
        "true v err",
    )
    _row(head)
    for s in report["candidates"]:
        tv = s["true_speed_rms_error"]
        cells = (
            f"{s['k1']:g}" + (" *" if s["online"] else ""),
            f"{s['vartheta']:g}",
            f"{s['theta1_hat']:.4f}",
            f"{s['theta2_hat']:.4f}",
            f"{s['settle_s']:.1f}",
            f"{s['residual_rms_counts']:.3f}",
            f"{s['horizon_residual_counts']:.3f}",
            f"{s['excitation_median']:.3g}",
            "n/a" if tv is None else f"{tv:.2e}",
        )
        _row(cells)
    online = [s for s in report["candidates"] if s["online"]]
    if online and online[0]["telemetry_max_rel_error"] is not None:
        print(
            f"* online gain; replay vs logged telemetry: max relative difference "
            f"{online[0]['telemetry_max_rel_error']:.1e} (telemetry is float32)"
        )
    if online and online[0].get("final_max_rel_error") is not None:
        print(
            f"* online gain; replay vs the run's own final estimates (its run record): max relative "
            f"difference {online[0]['final_max_rel_error']:.1e}"
        )
    if online and online[0].get("terms"):
        said = ", ".join(f"{n} {v:.4g}" for n, v in online[0]["terms"].items())
        print(f"* online gain; the position terms' final estimates (N m; torque_gain a ratio): {said}")
    print(f"recommended: {report['recommended']['why']}")
    gains = report.get("gains")
    if gains:
        print(
            f"tracking gains: alpha1 = {gains['alpha1']:.4g}, alpha2 = {gains['alpha2']:.4g} "
            f"(w = {gains['bandwidth']:.4g} rad/s): {gains['why']}"
        )
    tracking = report.get("tracking")
    if tracking:
        print_tracking(tracking)


def print_tracking(tracking: dict[str, Any]) -> None:
    m = tracking["model"]
    print(
        f"tracking gains in closed loop on the identified plant (eq. 1 with th1 = {m['theta1']:.4g}, "
        f"th2 = {m['theta2']:.4g}, vartheta = {m['vartheta']:g}; observer k1 = {m['observer_k1']:g}; "
        f"{m['samples']} samples of the run's reference; commands applied {m['applied_late_samples']} "
        f"samples late, as the drive reported), |r - y| over the last {TAIL:.0%}:"
    )
    _row(("alpha1", "alpha2", "rms", "max", "margin deg"))
    for p in tracking["candidates"]:
        stopped = p["rms_tracking_error"] is None
        _row(
            (
                f"{p['alpha1']:.4g}" + (" *" if p["online"] else ""),
                f"{p['alpha2']:.4g}",
                "stopped" if stopped else f"{p['rms_tracking_error']:.3e}",
                "stopped" if stopped else f"{p['max_tracking_error']:.3e}",
                f"{p['phase_margin_deg']:.1f}",
            )
        )
    for p in tracking["candidates"]:
        if p["stopped"]:
            print(f"alpha1 = {p['alpha1']:.4g}, alpha2 = {p['alpha2']:.4g}: stopped: {p['stopped']}")
    if any(p["online"] for p in tracking["candidates"]):
        print(f"* the run's own gains; the log measured rms {tracking['measured_rms_tracking_error']:.3e}")
    best = tracking["recommended"]
    pick = "" if best is None else f"alpha1 = {best['alpha1']:.4g}, alpha2 = {best['alpha2']:.4g}: "
    print(f"recommended tracking gains: {pick}{tracking['why']}.")
