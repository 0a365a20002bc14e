"""Offline closed loop: plant, encoder and controller stepped in simulated time.

The controller is :class:`drive.core.controller.AdaptiveController`, the same object that
runs over the bus, and positions go through the same count conversion as the drive's
encoder frames; a lockstep run over CAN therefore reproduces this one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drive.core.commissioning import Commissioning, Plan
from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.encoder import quantum, reading
from drive.core.excitation import level_series
from drive.core.reference import make_reference
from drive.core.timeline import NO_COMMAND, AppliedTorques
from drive.errors import ConfigError
from drive.settings.faults import FaultSettings
from drive.settings.plant import PlantFields
from emulator.drives.command_gate import CommandGate
from emulator.drives.faults import FaultInjector
from emulator.plants import Plant, plant_of

SIGNALS = ("t", "r", "x1", "y", "x2", "x2hat", "theta1_hat", "theta2_hat", "torque", "excitation")


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment; defaults are the paper's simulation section."""

    plant: str = "lugre"
    reference: str = "chirp"
    reference_params: dict[str, float] = field(default_factory=dict)
    duration: float = 150.0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    encoder_bits: int | None = None
    x1_0: float = 0.1
    x2_0: float = 0.5
    faults: FaultSettings = field(default_factory=FaultSettings)  # feedback lost on its way
    command_hold_samples: int = 2  # the drive's command freshness, as the emulated drive's
    # the motor: parameters, inertia, what the axis adds (its plant name and start: the above)
    model: PlantFields = field(default_factory=PlantFields)

    @property
    def ticks(self) -> int:
        return round(self.duration / self.controller.dt)


@dataclass
class SimulationResult:
    scenario: Scenario
    series: dict[str, np.ndarray]
    wall_time_s: float

    def summary(self) -> dict[str, Any]:
        """Final estimates and error norms over the last 20 % of the run."""
        s = self.series
        tail = s["t"] >= 0.8 * self.scenario.duration
        e = (s["r"] - s["x1"])[tail]
        ev = (s["x2hat"] - s["x2"])[tail]
        duration = self.scenario.ticks * self.scenario.controller.dt
        return {
            "plant": self.scenario.plant,
            "reference": self.scenario.reference,
            "duration_s": duration,
            "rate_hz": 1.0 / self.scenario.controller.dt,
            "k1": self.scenario.controller.observer.k1,
            "encoder_bits": self.scenario.encoder_bits,
            "theta1_hat": float(s["theta1_hat"][-1]),
            "theta2_hat": float(s["theta2_hat"][-1]),
            "rms_tracking_error": float(np.sqrt(np.mean(e * e))),
            "max_tracking_error": float(np.max(np.abs(e))),
            "rms_velocity_error": float(np.sqrt(np.mean(ev * ev))),
            "max_abs_torque": float(np.max(np.abs(s["torque"]))),
            "wall_time_s": self.wall_time_s,
            "realtime_factor": duration / self.wall_time_s if self.wall_time_s > 0 else math.inf,
        }


def plant_and_controller(scenario: Scenario) -> tuple[Plant, AdaptiveController]:
    """The plant at its initial state and a fresh controller for ``scenario``."""
    plant = plant_of(scenario.model, scenario.plant)
    config = scenario.controller
    if scenario.plant == "hydraulic" and config.hydraulic is None:
        raise ConfigError("the hydraulic plant needs a controller configured with hydraulic coefficients")
    if scenario.plant != "hydraulic" and config.hydraulic is not None:
        raise ConfigError(f"the {scenario.plant} plant needs a controller without hydraulic coefficients")
    plant.reset(scenario.x1_0, scenario.x2_0)
    reference = make_reference(scenario.reference, **scenario.reference_params)
    return plant, AdaptiveController(config, reference)


OFFLINE_FAULTS = ("drop_rate", "silence_s")


def simulate(scenario: Scenario) -> SimulationResult:
    """Run ``scenario`` and record every signal at every drive sample.

    With ``scenario.faults``, feedback frames are lost as the emulated drive loses them
    (the same seeded draws, sample for sample): the controller sees no position at those
    samples, the drive holds or zeroes the command as its rule says, and the controller
    bridges the gap as it does on the bus.  Only losses are modelled offline.
    """
    if scenario.faults.any:
        return _simulate_lossy(scenario)
    plant, ctrl = plant_and_controller(scenario)
    dt = scenario.controller.dt
    bits = scenario.encoder_bits
    q = None if bits is None else quantum(bits)
    n = scenario.ticks
    # the excitation comes from the speed estimates after the run, at once
    rec: dict[str, list[float]] = {name: [] for name in SIGNALS if name not in ("t", "excitation")}
    r_, x1_, y_, x2_ = rec["r"], rec["x1"], rec["y"], rec["x2"]
    xh_, th1_, th2_, u_ = rec["x2hat"], rec["theta1_hat"], rec["theta2_hat"], rec["torque"]
    obs = ctrl.observer
    step = ctrl.step
    start = time.perf_counter()
    for _ in range(n):
        x1 = plant.position
        y = x1 if q is None else reading(x1, q)
        torque = step(y)
        r_.append(ctrl.r)
        x1_.append(x1)
        y_.append(y)
        x2_.append(plant.velocity)
        xh_.append(obs.x2hat)
        th1_.append(obs.theta1_hat)
        th2_.append(obs.theta2_hat)
        u_.append(torque)
        plant.step(torque, dt)
    series = {"t": np.arange(n) * dt, **{name: np.asarray(values) for name, values in rec.items()}}
    # the monitor's level after each sample, as the controller's own monitor had it (to rounding)
    cfg = scenario.controller
    series["excitation"] = level_series(series["x2hat"], cfg.excitation_window, dt, cfg.observer.vartheta)
    wall = time.perf_counter() - start  # the record's arrays are part of the run's cost
    return SimulationResult(scenario, series, wall)


def _simulate_lossy(scenario: Scenario) -> SimulationResult:
    f = scenario.faults
    unsupported = (
        [
            name
            for name in ("duplicate_rate", "corrupt_rate", "stale_rate", "reorder_rate", "delay_samples")
            if getattr(f, name)
        ]
        + (["glitch_counts"] if f.glitch_counts else [])
        + (["drive_fault"] if f.drive_fault else [])
        + (["drive_disable"] if f.drive_disable else [])
    )
    if unsupported:
        raise ConfigError(
            f"faults {', '.join(unsupported)} are not modelled offline; only {', '.join(OFFLINE_FAULTS)}"
        )
    plant, ctrl = plant_and_controller(scenario)
    dt = scenario.controller.dt
    bits = scenario.encoder_bits
    q = None if bits is None else quantum(bits)
    hold = scenario.command_hold_samples
    injector = FaultInjector(f, dt)
    gate = CommandGate(hold)
    timeline = AppliedTorques(hold)
    obs = ctrl.observer
    rec: dict[str, list[float]] = {name: [] for name in (*SIGNALS, "delivered")}
    placeholder = b"feedback"
    last: int | None = None
    age = NO_COMMAND  # of the command applied over the last sample
    start = time.perf_counter()
    for k in range(scenario.ticks):
        x1 = plant.position
        y = x1 if q is None else reading(x1, q)
        delivered = any(frame is placeholder for frame in injector.feedback(placeholder, k))
        if delivered:
            if last is None:
                ctrl.observe(y)
            else:
                timeline.report(k - 1, age)
                ctrl.observe(y, k - last, timeline.torque_sum(last, k))
            timeline.command(k, ctrl.command())
            gate.offer(k, ctrl.torque, k)
            last = k
        torque, age = gate.select(k)
        for name, value in (
            ("t", k * dt),
            ("r", ctrl.r),
            ("x1", x1),
            ("y", y),
            ("x2", plant.velocity),
            ("x2hat", obs.x2hat),
            ("theta1_hat", obs.theta1_hat),
            ("theta2_hat", obs.theta2_hat),
            ("torque", torque),
            ("excitation", ctrl.excitation.level),
            ("delivered", float(delivered)),
        ):
            rec[name].append(value)
        plant.step(torque, dt)
    wall = time.perf_counter() - start
    return SimulationResult(scenario, {name: np.asarray(v) for name, v in rec.items()}, wall)


def ideal_torque(result: SimulationResult) -> np.ndarray:
    """The paper's ``u*`` (eq. 21): eq. (22) with the true speed and nominal friction."""
    scenario = result.scenario
    s = result.series
    theta1, theta2 = plant_of(scenario.model, scenario.plant).nominal_friction()
    cfg = scenario.controller
    ref = make_reference(scenario.reference, **scenario.reference_params)
    derivs = np.array([ref(t)[1:] for t in s["t"]])
    v = cfg.observer.vartheta
    u = (
        theta1 * s["x2"]
        + theta2 * np.tanh(v * s["x2"])
        + derivs[:, 1]
        - cfg.gains.alpha1 * (s["x1"] - s["r"])
        - cfg.gains.alpha2 * (s["x2"] - derivs[:, 0])
    )
    return np.asarray(cfg.inertia * u)


def commission_offline(
    model: PlantFields, plan: Plan, encoder_bits: int, longest_s: float = 120.0
) -> Commissioning:
    """``drive commission``'s script against the plant ``model`` describes, from rest at
    its initial position, with no bus: each torque held one sample, the encoder read at
    ``encoder_bits``.  The script, done (or stopped by :class:`CommissionStop`), holds
    the record to identify from."""
    plant = plant_of(model)
    plant.reset(model.initial_position, 0.0)
    script = Commissioning(plan)
    q = quantum(encoder_bits)
    for k in range(round(longest_s / plan.dt)):
        if script.done:
            break
        plant.step(script.step(k, reading(plant.position, q)), plan.dt)
    return script
