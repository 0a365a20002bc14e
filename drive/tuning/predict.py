"""Tracking gains judged in closed loop on the plant a log identified (pure: no file, no bus).

A log cannot show how other tracking gains would have tracked: every position in it
answers the run's own commands.  What the replay gives instead is the plant, identified:
eq. (1) with the recommended candidate's final estimates.  Each pair of gains then runs
the controller (the object that runs on the bus) against that model, from where the run
started (its first position, and the speed its next positions say it had), with the
run's reference over the run's length, the run's encoder, and each command applied as
many samples late as the log's drive reported.  The run's own gains go through the same
prediction, beside what the log measured: how far the model can be trusted.  An adaptive
loop's tracking depends on how its estimates settled, so the prediction holds best for
a run long enough for them to settle, on a plant that eq. (1) describes.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.encoder import quantum, reading
from drive.core.laws import TrackingGains
from drive.core.reference import Reference
from drive.errors import ConfigError, SafetyFault

TAIL = 0.2  # the last fifth of the run, as the run's summary measures tracking


@dataclass(frozen=True)
class IdentifiedPlant:
    """Eq. (1), ``x2' = u / J - theta1 x2 - theta2 tanh(vartheta x2)``, at identified values
    (per unit inertia, as the observer estimates them)."""

    theta1: float
    theta2: float
    vartheta: float
    inertia: float

    def step(self, x1: float, x2: float, torque: float, h: float) -> tuple[float, float]:
        """``(x1, x2)`` after ``h`` s with ``torque`` held: two classical Runge-Kutta steps
        (the model's fastest mode, ``theta1 + theta2 vartheta`` near rest, is a few hundred
        per second: a tenth of a step's stability limit at 1 kHz)."""
        u = torque / self.inertia
        t1, t2, v = self.theta1, self.theta2, self.vartheta
        s = 0.5 * h  # the step of each of the two
        for _ in range(2):
            a1 = u - t1 * x2 - t2 * math.tanh(v * x2)
            mid = x2 + 0.5 * s * a1
            a2 = u - t1 * mid - t2 * math.tanh(v * mid)
            mid = x2 + 0.5 * s * a2
            a3 = u - t1 * mid - t2 * math.tanh(v * mid)
            end = x2 + s * a3
            a4 = u - t1 * end - t2 * math.tanh(v * end)
            x1 += s * x2 + s * s * (a1 + a2 + a3) / 6.0
            x2 += s * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        return x1, x2


def initial_speed(
    plant: IdentifiedPlant, position: Any, torque_sum: Any, samples_since: Any, dt: float, fit: int = 50
) -> float:
    """The speed at ``position[0]`` that best explains the next positions (up to ``fit``,
    and not past the first gap: ``samples_since[i]`` must be 1) under the torques the log
    says were held before each, by least squares on the model: an encoder's steps average
    out of a fit over tens of samples where one difference would be off by a count."""
    n = 0
    while n < min(fit, len(position) - 1) and samples_since[n + 1] == 1:
        n += 1
    if n < 2:
        return 0.0
    position = [float(y) for y in position[: n + 1]]
    torque = [float(u) for u in torque_sum[: n + 1]]  # one sample each: the torque held

    def positions(x2: float) -> list[float]:
        x1, out = position[0], []
        for i in range(1, n + 1):
            x1, x2 = plant.step(x1, x2, torque[i], dt)
            out.append(x1)
        return out

    speed, delta = 0.0, 1e-3
    for _ in range(3):  # Gauss-Newton: the positions are nearly affine in the start's speed
        here, moved = positions(speed), positions(speed + delta)
        slope = [(b - a) / delta for a, b in zip(here, moved, strict=True)]
        miss = [y - a for y, a in zip(position[1 : n + 1], here, strict=True)]
        speed += sum(j * r for j, r in zip(slope, miss, strict=True)) / sum(j * j for j in slope)
    return speed


def phase_margin_deg(alpha1: float, alpha2: float, delay_s: float) -> float:
    """Phase margin of the tracking error's loop ``(alpha2 s + alpha1) / s^2`` with a
    delay of ``delay_s``: it crosses over where ``w^4 = alpha2^2 w^2 + alpha1^2``."""
    wc = math.sqrt(0.5 * (alpha2 * alpha2 + math.sqrt(alpha2**4 + 4.0 * alpha1 * alpha1)))
    return math.degrees(math.atan2(alpha2 * wc, alpha1) - wc * delay_s)


@dataclass(frozen=True)
class GainPrediction:
    """One pair of tracking gains, in closed loop on the identified plant."""

    alpha1: float
    alpha2: float
    rms_tracking_error: float | None  # rad, |r - y| over the last TAIL of the run; None: stopped
    max_tracking_error: float | None
    phase_margin_deg: float
    online: bool = False  # the run's own gains
    stopped: str | None = None  # why the controller stopped the predicted run (a divergence)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ModelRun:
    """The run to predict: ``samples`` samples of ``reference`` on ``plant`` from ``start``
    (position, speed), read by an encoder of ``encoder_bits``, each command applied over the
    sample ``delay`` samples after the one it answers (zero torque before)."""

    plant: IdentifiedPlant
    reference: Reference
    samples: int
    start: tuple[float, float]
    delay: int
    encoder_bits: int

    def closed_loop(self, config: ControllerConfig) -> tuple[float, float]:
        """RMS and largest ``|r - y|`` over the last :data:`TAIL` of the run, under the
        controller of ``config``."""
        if self.samples < 2:
            raise ConfigError(f"a closed loop of {self.samples} samples predicts nothing")
        ctrl = AdaptiveController(config, self.reference)
        q = quantum(self.encoder_bits)
        h = config.dt
        step = self.plant.step
        x1, x2 = self.start
        queue: deque[float] = deque([0.0] * self.delay)  # commands sent, not applied yet
        applied = 0.0  # over the last sample
        tail_from = self.samples - max(1, round(TAIL * self.samples))
        sq, largest, n = 0.0, 0.0, 0
        for k in range(self.samples):
            if k:
                ctrl.observe(reading(x1, q), 1, applied)  # the drive reports what it applied
            else:
                ctrl.observe(reading(x1, q))
            queue.append(ctrl.command())
            if k >= tail_from:
                e = abs(ctrl.tracking_error)
                sq += e * e
                largest = max(largest, e)
                n += 1
            applied = queue.popleft()  # over [k, k + 1]: the answer to sample k - delay
            x1, x2 = step(x1, x2, applied, h)
        return math.sqrt(sq / n), largest

    def predict(
        self,
        config: ControllerConfig,
        gains: list[tuple[float, float]],
        online: tuple[float, float] | None,
        margin_delay_s: float,
        progress: Callable[[float], None] | None = None,
    ) -> list[GainPrediction]:
        """:meth:`closed_loop` of ``config`` with each pair of ``gains`` in place of its own
        (``online``: the pair the run used, marked); phase margins against ``margin_delay_s``."""
        out = []
        for i, (a1, a2) in enumerate(gains):
            margin = phase_margin_deg(a1, a2, margin_delay_s)
            try:
                rms, largest = self.closed_loop(replace(config, gains=TrackingGains(a1, a2)))
            except SafetyFault as exc:  # the controller's own guard stopped it: diverged
                out.append(GainPrediction(a1, a2, None, None, margin, (a1, a2) == online, str(exc)))
            else:
                out.append(GainPrediction(a1, a2, rms, largest, margin, (a1, a2) == online))
            if progress is not None:
                progress((i + 1) / len(gains))
        return out
