"""Replaying the observer over a logged run with candidate gains, and scoring each.

The observer needs only position and applied torque, so a log holds everything to rerun
it.  With the gain that ran online it reproduces the controller's telemetry (to float32,
the telemetry's precision).  Scores need no true speed: the residual of the position
increment the observer predicts one sample ahead against the measured one; where the log
holds the emulator's truth frames, the true speed error is reported too.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drive.core.encoder import CountCell, quantum
from drive.core.excitation import ExcitationMonitor, level_series
from drive.core.observer import FrictionObserver, ObserverParams, ObserverState, paper_initial_state
from drive.core.terms import AxisTerms, PositionTerms
from drive.errors import ConfigError
from drive.tuning.traffic import LoggedRun

try:  # the replay's loops in C (drive/tuning/_replay_kernel.c), where the wheel built them
    from drive.tuning import _replay_kernel as _kernel
except ImportError:
    _kernel = None  # type: ignore[assignment]
KERNEL_BUILT = _kernel is not None

SETTLE_BAND = 0.05  # relative band around the final estimate that counts as settled
RESIDUAL_TIE = 0.02  # residuals closer than this (relative) do not rank candidates
HORIZON = 20  # samples the model free-runs for the horizon residual
ANCHOR_STRIDE = 4  # an anchor every this many samples


def anchors(n: int, horizon: int) -> range:
    """The samples the horizon residual free-runs from: every ``ANCHOR_STRIDE`` over the
    last 80 % of a run of ``n`` samples, each with ``horizon`` samples after it."""
    return range(int(0.2 * n), n - horizon, ANCHOR_STRIDE)


@dataclass(frozen=True)
class ReplaySetup:
    """What the online controller was, besides the gains under test."""

    dt: float = 1e-3
    encoder_bits: int = 16
    inertia: float = 1.0
    initial: str = "estimates"
    initial_estimates: ObserverState = field(default_factory=ObserverState)
    excitation_window: float = 2.0
    count_cell: bool = True  # the controller's position_quantum: see drive.core.encoder.CountCell
    position_step: float | None = None  # rad of the drive's positions (None: a count of encoder_bits)
    terms: AxisTerms | None = None  # the position terms it estimated (controller.terms)
    input_scale: float = 100.0  # the torque limit over the inertia, rad/s^2: the terms' torque gain's scale

    @property
    def q(self) -> float:
        """The step of the positions, rad."""
        return quantum(self.encoder_bits) if self.position_step is None else self.position_step


@dataclass
class ReplayResult:
    k1: float
    vartheta: float
    t: np.ndarray
    x2hat: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    excitation: np.ndarray
    residual_counts: np.ndarray
    horizon_rms_counts: float = math.nan
    horizon: int = HORIZON
    terms: np.ndarray | None = None  # (samples, terms): the position terms' estimates, where any

    def settle_time(self) -> float:
        """Seconds from the log's first position after which both estimates stay within the
        band of their final value (the drive's clock may have run long before the log began)."""
        outside = np.zeros(self.t.size, dtype=bool)
        for series in (self.theta1, self.theta2):
            final = series[-1]
            outside |= np.abs(series - final) > SETTLE_BAND * abs(final) + 0.01
        idx = np.flatnonzero(outside)
        settled = self.t[idx[-1] + 1] if idx.size and idx[-1] + 1 < self.t.size else self.t[0]
        return float(settled - self.t[0])

    def scores(self, run: LoggedRun) -> dict[str, Any]:
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged replay scores inf or nan
            return self._scores(run)

    def _scores(self, run: LoggedRun) -> dict[str, Any]:
        tail = slice(int(0.2 * self.t.size), None)
        res = self.residual_counts[tail]
        out: dict[str, Any] = {
            "k1": self.k1,
            "vartheta": self.vartheta,
            "theta1_hat": float(self.theta1[-1]),
            "theta2_hat": float(self.theta2[-1]),
            "settle_s": self.settle_time(),
            "residual_rms_counts": float(np.sqrt(np.mean(res * res))),
            "horizon_residual_counts": self.horizon_rms_counts,
            "horizon_samples": self.horizon,
            "excitation_median": float(np.median(self.excitation[tail])),
            "true_speed_rms_error": None,
        }
        if run.truth_index.size:
            pos = np.searchsorted(run.index, run.truth_index)
            ok = (pos < run.index.size) & (run.index[np.minimum(pos, run.index.size - 1)] == run.truth_index)
            late = run.truth_index >= run.index[0] + 0.2 * (run.index[-1] - run.index[0])
            sel = ok & late
            if sel.any():
                err = self.x2hat[pos[sel]] - run.truth_speed[sel]
                out["true_speed_rms_error"] = float(np.sqrt(np.mean(err * err)))
        return out


def replay(
    run: LoggedRun,
    setup: ReplaySetup,
    k1: float,
    vartheta: float,
    progress: Callable[[float], None] | None = None,
    horizon: int = HORIZON,
) -> ReplayResult:
    """Run the observer over the logged samples with ``k1`` and ``vartheta``."""
    params = ObserverParams(k1=k1, vartheta=vartheta)
    q = setup.q
    y = run.position
    n = y.size
    terms = None if setup.terms is None else PositionTerms(setup.terms, setup.input_scale)
    obs = FrictionObserver(params, None, terms)
    found = None if terms is None else np.zeros((n, len(terms.estimates)))
    obs.reset(
        paper_initial_state(params, float(y[0])) if setup.initial == "paper" else setup.initial_estimates
    )
    cell = CountCell(q) if setup.count_cell else None
    if cell is not None:
        cell.start(float(y[0]))
    monitor = ExcitationMonitor(setup.excitation_window, setup.dt, vartheta)
    x2h = np.empty(n)
    th1 = np.empty(n)
    th2 = np.empty(n)
    exc = np.empty(n)
    resid = np.zeros(n)
    x2h[0], th1[0], th2[0] = obs.x2hat, obs.theta1_hat, obs.theta2_hat
    monitor.update(obs.x2hat, obs.tanh_x2hat)
    exc[0] = monitor.level
    since = run.samples_since
    torque_sum = run.torque_sum
    index = run.index
    dt, inertia = setup.dt, setup.inertia
    step = max(1, n // 20)
    for i in range(1, n):
        samples = int(since[i])
        # the controller's own expressions (AdaptiveController.observe), so the replay is exact
        u = float(torque_sum[i]) / (samples * inertia)
        h = samples * dt
        x = obs.x2hat
        if terms is not None:  # held at the sample's start, as AdaptiveController.observe holds them
            terms.regress(float(y[i - 1]))
        accel = obs.acceleration(u)
        dy = float(y[i]) - float(y[i - 1])
        resid[i] = (dy - (h * x + 0.5 * h * h * accel)) / q
        obs.update(dy if cell is None else cell.increment(float(y[i]), h * x), u, h)
        monitor.update(obs.x2hat, obs.tanh_x2hat)
        x2h[i], th1[i], th2[i], exc[i] = obs.x2hat, obs.theta1_hat, obs.theta2_hat, monitor.level
        if found is not None and terms is not None:
            found[i] = terms.estimates
        if progress is not None and i % step == 0:
            progress(i / n)
    result = ReplayResult(k1, vartheta, index * dt, x2h, th1, th2, exc, resid)
    result.terms = found
    result.horizon = horizon
    result.horizon_rms_counts = horizon_residual(run, result, setup, horizon)
    return result


def replay_many(
    run: LoggedRun,
    setup: ReplaySetup,
    candidates: list[tuple[float, float]],
    progress: Callable[[float], None] | None = None,
    horizon: int = HORIZON,
    engine: str | None = None,
    out: Buffers | None = None,
) -> list[ReplayResult]:
    """:func:`replay` of every ``(k1, vartheta)`` candidate in one pass over the log: the
    same expressions, so each result equals its one-at-a-time replay to the last bits of
    rounding (``tests/test_tuning.py``).

    ``engine``: ``"kernel"``, the C loops of ``drive/tuning/_replay_kernel.c`` (built into
    the wheel), the candidates split over the processor's cores; ``"numpy"``, the candidates
    side by side in numpy arrays (an editable install or a pure wheel, where the kernel is
    not built); ``None``, the kernel where it is built.  ``out``: where the kernel writes the
    series (:func:`buffers`; the results are views of it), else new arrays."""
    if not candidates:
        return []
    engine = _engine(engine)
    if setup.terms is not None:  # the grid's engines model friction alone: one replay each
        return [replay(run, setup, a, b, None, horizon) for a, b in candidates]
    grid = _Grid(run, setup, candidates)
    series = grid.kernel(horizon, progress, out) if engine == "kernel" else grid.numpy(horizon, progress)
    x2h, t1, t2, levels, resid, horizons = series
    results = []
    t = run.index * setup.dt
    for j, (a, b) in enumerate(candidates):
        result = ReplayResult(a, b, t, x2h[j], t1[j], t2[j], levels[j], resid[j])
        result.horizon, result.horizon_rms_counts = horizon, float(horizons[j])
        results.append(result)
    return results


def _engine(engine: str | None) -> str:
    """The replay engine asked for, checked; ``None``: the kernel where it is built."""
    if engine is None:
        return "kernel" if KERNEL_BUILT else "numpy"
    if engine not in ("kernel", "numpy") or (engine == "kernel" and not KERNEL_BUILT):
        raise ConfigError(
            f"replay engine {engine!r}: expected 'numpy'" + (" or 'kernel'" if KERNEL_BUILT else "")
        )
    return engine


BLOCK = 20  # candidates score_many replays at once with the kernel, in one set of buffers

# the kernel's series of a block of candidates, (rows, samples) each: x2hat, theta1, theta2,
# the excitation level, the one-sample residual
Buffers = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def buffers(rows: int, samples: int) -> Buffers:
    """Room for the kernel's series of ``rows`` candidates over ``samples`` samples."""
    x2h, t1, t2, level, resid = (np.empty((rows, samples)) for _ in range(5))
    return x2h, t1, t2, level, resid


def score_many(
    run: LoggedRun,
    setup: ReplaySetup,
    candidates: list[tuple[float, float]],
    progress: Callable[[float], None] | None = None,
    horizon: int = HORIZON,
    engine: str | None = None,
) -> list[dict[str, Any]]:
    """The scores of :func:`replay_many`'s results (the same figures), with the kernel a block
    of :data:`BLOCK` candidates at a time in one set of buffers: a hundred candidates over a
    long log need the memory of twenty, and memory a process touches for the first time is
    much of a big grid's replay (a page fault per page; 0.4 s for a hundred candidates' 240 MB
    on the machine of docs/speed.md).  The numpy engine replays them all at once: its cost is
    a call per sample, which more candidates side by side share."""
    engine = _engine(engine)
    m, n = len(candidates), run.position.size
    size = min(m, BLOCK) if engine == "kernel" else m
    out = buffers(size, n) if engine == "kernel" and m else None
    scores: list[dict[str, Any]] = []
    for j in range(0, m, max(size, 1)):
        part = candidates[j : j + size]
        where = None if out is None else tuple(b[: len(part)] for b in out)
        shown = None if progress is None else _share(progress, j / m, len(part) / m)
        results = replay_many(run, setup, part, shown, horizon, engine, where)  # type: ignore[arg-type]
        scores.extend(r.scores(run) for r in results)
    return scores


def _share(progress: Callable[[float], None], start: float, width: float) -> Callable[[float], None]:
    """``progress`` of the whole, as one block of it reports its own."""
    return lambda f: progress(start + f * width)


# each candidate's x2hat, theta1, theta2, excitation and one-sample residual series, and
# its horizon residual
Series = tuple[
    list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray], np.ndarray
]


class _Grid:
    """The candidates of a grid over a log: the inputs both engines take, and where each
    candidate starts."""

    def __init__(self, run: LoggedRun, setup: ReplaySetup, candidates: list[tuple[float, float]]) -> None:
        self.run, self.setup = run, setup
        self.k1 = np.array([c[0] for c in candidates], dtype=float)
        self.v = np.array([c[1] for c in candidates], dtype=float)
        self.q = setup.q
        y = run.position
        self.n, self.m = y.size, self.k1.size
        self.starts = _starts(setup, candidates, float(y[0]))
        since = run.samples_since.astype(float)
        self.h = since * setup.dt
        self.u = run.torque_sum / (np.maximum(since, 1.0) * setup.inertia)
        self.dy = np.diff(y, prepend=y[0])

    def kernel(self, horizon: int, progress: Callable[[float], None] | None, out: Buffers | None) -> Series:
        """The C loops, each over a share of the candidates in its own thread (they release
        the interpreter's lock, and a candidate's figures do not depend on the split); a
        candidate's series is a row, contiguous, as its scores read it, in ``out`` if given."""
        run, setup, v = self.run, self.setup, self.v
        y = np.ascontiguousarray(run.position, dtype=float)
        n, m = self.n, self.m
        x2h, t1, t2, level, resid = buffers(m, n) if out is None else out
        if any(b.shape != (m, n) or not b.flags.c_contiguous for b in (x2h, t1, t2, level, resid)):
            raise ValueError(f"replay buffers: expected C-contiguous ({m}, {n}) arrays")
        x2h[:, 0], t1[:, 0], t2[:, 0] = self.starts
        resid[:, 0] = 0.0  # the first sample has no residual (the kernel writes the rest)
        held = np.full(m, float(y[0]))
        half = CountCell(self.q).half
        probe = ExcitationMonitor(setup.excitation_window, setup.dt, 1.0)  # its window, in blocks
        args = (self.u, self.h, self.dy, y, self.k1, v, x2h, t1, t2, resid, level, held)
        rest = (setup.count_cell, half, self.q, setup.dt, probe.blocks, probe.block)
        _across(m, lambda j0, j1: _kernel.observe(*args, *rest, j0, j1))
        if progress is not None:
            progress(0.6)
        sums = np.zeros(m)
        every = anchors(n, horizon)
        frame = (y, self.u, self.h, v, x2h, t1, t2, sums)
        _across(m, lambda j0, j1: _kernel.horizon(*frame, horizon, every.start, every.step, j0, j1))
        horizons = np.sqrt(sums / len(every)) / self.q if len(every) else np.full(m, math.nan)
        if progress is not None:
            progress(1.0)
        return list(x2h), list(t1), list(t2), list(level), list(resid), horizons

    def numpy(self, horizon: int, progress: Callable[[float], None] | None) -> Series:
        """The candidates side by side in numpy arrays, a sample at a time: a candidate's
        series is a column (a view)."""
        run, setup, k1, v, q = self.run, self.setup, self.k1, self.v, self.q
        y = run.position
        n, m = self.n, self.m
        x2h, t1, t2 = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
        x2h[0], t1[0], t2[0] = self.starts
        tv, acc, w, tmp = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
        # each candidate's own position in its count's cell (CountCell), where the run had one
        cell = setup.count_cell
        half = CountCell(q).half
        held, last, fed = np.full(m, float(y[0])), np.empty(m), np.empty(m)
        mul, sub, add = np.multiply, np.subtract, np.add
        step = max(1, n // 20)
        inputs = zip(self.u.tolist(), self.h.tolist(), self.dy.tolist(), y.tolist(), strict=True)
        next(inputs)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging candidate goes to inf, alone
            for i, (u, h, dy, yi) in enumerate(inputs, start=1):
                # FrictionObserver.update for every candidate, its expressions in its order; a
                # few ufuncs into buffers, since at a hundred candidates each call's overhead
                # is the cost
                xp, a1, a2, row = x2h[i - 1], t1[i - 1], t2[i - 1], x2h[i]
                mul(v, xp, out=tv)
                np.tanh(tv, out=tv)
                mul(a1, xp, out=acc)
                sub(u, acc, out=acc)
                mul(a2, tv, out=tmp)
                acc -= tmp  # u - th1 x - th2 tanh(v x)
                mul(h, xp, out=w)
                if cell:  # CountCell.increment: the prediction held within the cell's inner half
                    held, last = last, held
                    add(last, w, out=held)
                    # np.clip's Python wrappers cost more than the two ufuncs at this size
                    np.minimum(np.maximum(held, yi - half, out=held), yi + half, out=held)
                    sub(held, last, out=fed)
                    w -= fed
                else:
                    w -= dy  # h x - dy
                mul(h, acc, out=row)
                row += xp
                mul(k1, w, out=tmp)
                row -= tmp  # x + h accel - k1 w
                w *= v
                mul(w, xp, out=tmp)
                add(a1, tmp, out=t1[i])
                mul(w, tv, out=tmp)
                add(a2, tmp, out=t2[i])
                if progress is not None and i % step == 0:
                    progress(i / n)
            resid = _one_sample_residuals(x2h, t1, t2, v, self.h, self.u, self.dy, q)
            horizons = _horizon_residuals(run, x2h, t1, t2, v, setup, horizon)
            # one candidate at a time, its speeds copied out (a column fits the cache, and the
            # copy reuses the last one's memory): no transposed array of them all is made
            window, dt = setup.excitation_window, setup.dt
            levels = [
                level_series(np.ascontiguousarray(x2h[:, j]), window, dt, float(v[j])) for j in range(m)
            ]
        return list(x2h.T), list(t1.T), list(t2.T), levels, list(resid.T), horizons


def _across(m: int, call: Callable[[int, int], None]) -> None:
    """``call(j0, j1)`` over the candidates ``0 <= j < m`` split in one share a core, each
    share in its own thread (the calling one takes the first)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    parts = max(1, min(cores, m))
    bounds = [m * k // parts for k in range(parts + 1)]
    shares = list(itertools.pairwise(bounds))
    if parts == 1:
        call(0, m)
        return
    with ThreadPoolExecutor(parts - 1) as pool:
        others = [pool.submit(call, j0, j1) for j0, j1 in shares[1:]]
        call(*shares[0])
        for f in others:
            f.result()


def _starts(
    setup: ReplaySetup, candidates: list[tuple[float, float]], y0: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each candidate's initial speed and friction estimates, as its own controller's."""
    starts = [
        paper_initial_state(ObserverParams(k1=a, vartheta=b), y0)
        if setup.initial == "paper"
        else setup.initial_estimates
        for a, b in candidates
    ]
    return (
        np.array([s.x2hat for s in starts]),
        np.array([s.theta1_hat for s in starts]),
        np.array([s.theta2_hat for s in starts]),
    )


def _one_sample_residuals(
    x2h: np.ndarray,
    t1: np.ndarray,
    t2: np.ndarray,
    v: np.ndarray,
    h_all: np.ndarray,
    u_all: np.ndarray,
    dy_all: np.ndarray,
    q: float,
) -> np.ndarray:
    """The one-sample residual of each sample and candidate, in counts, from the estimates
    before it: (dy - (h x + h^2 / 2 (u - th1 x - th2 tanh(v x)))) / q, in place, since at a
    hundred candidates each temporary is an array of the whole run's, to be allocated and
    touched."""
    n, m = x2h.shape
    mul, sub, add = np.multiply, np.subtract, np.add
    xp, a1, a2 = x2h[:-1], t1[:-1], t2[:-1]
    hs, us = h_all[1:, None], u_all[1:, None]
    resid = np.zeros((n, m))
    r, tmp = resid[1:], np.empty((n - 1, m))
    mul(v, xp, out=r)
    np.tanh(r, out=r)
    r *= a2
    mul(a1, xp, out=tmp)
    sub(us, tmp, out=tmp)
    sub(tmp, r, out=r)  # the acceleration
    r *= 0.5 * hs * hs
    mul(hs, xp, out=tmp)
    add(tmp, r, out=r)
    sub(dy_all[1:, None], r, out=r)
    r /= q
    return resid


def _horizon_residuals(
    run: LoggedRun,
    x2h: np.ndarray,
    t1: np.ndarray,
    t2: np.ndarray,
    v: np.ndarray,
    setup: ReplaySetup,
    horizon: int,
) -> np.ndarray:
    """:func:`horizon_residual` of every candidate, every anchor at once."""
    y = run.position
    n = y.size
    every = anchors(n, horizon)
    at = np.arange(every.start, every.stop, every.step)
    if at.size == 0:
        return np.full(x2h.shape[1], math.nan)
    since, torque_sum = run.samples_since, run.torque_sum
    dt, inertia = setup.dt, setup.inertia
    x, a1, a2 = x2h[at], t1[at], t2[at]
    p = np.repeat(y[at][:, None], x2h.shape[1], axis=1)
    for j in range(1, horizon + 1):
        idx = at + j
        samples = since[idx].astype(float)[:, None]
        h = samples * dt
        accel = torque_sum[idx][:, None] / (samples * inertia) - a1 * x - a2 * np.tanh(v * x)
        p = p + h * x
        x = x + h * accel
    e = y[at + horizon][:, None] - p
    rms: np.ndarray = np.sqrt(np.mean(e * e, axis=0)) / setup.q
    return rms


def horizon_residual(run: LoggedRun, result: ReplayResult, setup: ReplaySetup, horizon: int) -> float:
    """RMS, in counts, of the position ``horizon`` samples ahead as the observer's model
    predicts it against the measured one, over the last 80 % of the run.

    From each anchor (every ``ANCHOR_STRIDE`` samples) the model free-runs from the
    replayed estimates there, on the torques the drive reported, and is re-anchored on
    the measurement at the next anchor.  Over one sample the position moves by ``h``
    times the held speed estimate (the mean speed of the sample, as the exact-increment
    update makes it), and the speed by ``h`` times the model's acceleration.  A one-step
    residual is all quantisation; over tens of samples, a speed or friction error adds up
    and candidates separate.
    """
    y = run.position
    n = y.size
    since = run.samples_since
    torque_sum = run.torque_sum
    dt, inertia, v = setup.dt, setup.inertia, result.vartheta
    x2h, th1, th2 = result.x2hat, result.theta1, result.theta2
    terms = None if setup.terms is None else PositionTerms(setup.terms, setup.input_scale)
    found = result.terms
    sq = 0.0
    count = 0
    for i in anchors(n, horizon):
        x, a1, a2, p = float(x2h[i]), float(th1[i]), float(th2[i]), float(y[i])
        if terms is not None and found is not None:  # the model's terms as they were at the anchor
            terms.estimates = [float(e) for e in found[i]]
        for j in range(i + 1, i + horizon + 1):
            samples = int(since[j])
            h = samples * dt
            u = float(torque_sum[j]) / (samples * inertia)
            accel = u - a1 * x - a2 * math.tanh(v * x)
            if terms is not None:
                terms.regress(p)
                accel -= terms.held(u)
            p += h * x
            x += h * accel
        e = float(y[i + horizon]) - p
        sq += e * e
        count += 1
    return math.sqrt(sq / count) / setup.q if count else math.nan


def telemetry_mismatch(run: LoggedRun, result: ReplayResult) -> float | None:
    """Largest relative difference between logged telemetry and the replay at its ticks."""
    tel = run.telemetry
    if not tel or tel["tick"].size == 0:
        return None
    ticks = tel["tick"]
    pos = np.searchsorted(run.index, ticks)
    valid = pos < run.index.size
    valid[valid] = run.index[pos[valid]] == ticks[valid]
    if not valid.any():
        return None
    worst = 0.0
    for key, series in (("speed", result.x2hat), ("theta1", result.theta1), ("theta2", result.theta2)):
        logged = tel[key][valid]
        replayed = series[pos[valid]]
        scale = np.maximum(np.abs(replayed), 1e-3)
        worst = max(worst, float(np.max(np.abs(logged - replayed) / scale)))
    return worst


def recommend(scores: list[dict[str, Any]]) -> tuple[dict[str, Any], str]:
    """The candidate to use, and why in one sentence.

    The smallest horizon residual wins: the position the observer's model predicts tens
    of samples ahead, on the logged torques, against the measured one.  Where residuals
    lie within ``RESIDUAL_TIE`` of the smallest, they cannot rank the candidates, and the
    one whose estimates settle first wins (and the sentence says so).  A candidate whose
    replay diverged (a residual that is not finite) is never recommended.
    """
    key = "horizon_residual_counts"
    finite = [s for s in scores if math.isfinite(s[key])]
    if not finite:
        raise ConfigError(
            "every candidate's replay diverged (its residuals are not finite): try larger k1, or "
            "check the run's settings (inertia, encoder, rate)"
        )
    diverged = len(scores) - len(finite)
    scores = finite
    least = min(s[key] for s in scores)
    close = [s for s in scores if s[key] <= least * (1.0 + RESIDUAL_TIE)]
    best = close[0]
    horizon = best["horizon_samples"]
    if len(close) == 1:
        others = sorted(s[key] for s in scores if s is not best)
        why = (
            f"k1 = {best['k1']:g}, vartheta = {best['vartheta']:g}: the smallest {horizon}-sample "
            f"prediction residual, {best[key]:.3f} counts rms"
            + (f" (next {others[0]:.3f})" if others else "")
            + f"; the one-step residuals ({least_one_step(scores):.3f} counts and up) are the encoder's "
            "quantisation and cannot rank"
        )
    else:
        best = min(close, key=lambda s: s["settle_s"])
        why = (
            f"k1 = {best['k1']:g}, vartheta = {best['vartheta']:g}: {len(close)} candidates predict the "
            f"position {horizon} samples ahead equally well (residuals within {100 * RESIDUAL_TIE:.0f} %, "
            f"{least:.3f} counts rms), and its estimates settle first"
        )
    why += f"; settled within {100 * SETTLE_BAND:.0f} % after {best['settle_s']:.1f} s"
    if diverged:
        why += f"; {diverged} candidate{'s' if diverged > 1 else ''} diverged in the replay"
    if best["true_speed_rms_error"] is not None:
        why += f"; true speed error {best['true_speed_rms_error']:.2e} rad/s rms"
    return best, why + "."


def least_one_step(scores: list[dict[str, Any]]) -> float:
    return float(min(s["residual_rms_counts"] for s in scores))


def stderr_progress(label: str) -> Callable[[float], None] | None:
    """A progress line on a terminal; nothing when stderr is a file or a pipe."""
    if not sys.stderr.isatty():
        return None

    def show(fraction: float) -> None:
        done = round(30 * fraction)
        bar = "#" * done + "." * (30 - done)
        print(f"\r{label} [{bar}] {100 * fraction:3.0f} %", end="", file=sys.stderr, flush=True)

    return show
