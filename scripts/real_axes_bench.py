"""The law against the loop a drive ships, on axes that are not the paper's (issue 39).

Offline, on the emulator's plants with what each axis adds, a 16-bit encoder at 1 kHz:
sines of 0.1, 1 and 5 Hz (0.4 rad, less where the peak torque would pass half the limit),
20 s each, the RMS of ``r - x1`` (the true position) after the first 2 s, for

- ``paper gains``: the law as it ran before, alpha1 = alpha2 = 100, k1 = 1;
- ``bandwidth``: the law with :func:`drive.core.laws.axis_bandwidth`'s three poles, the
  error's integral and ``k1 = w`` (the gains ``drive commission`` writes; ``--k1-share``:
  another multiple of ``w``);
- ``+ terms``: that, with the position terms the axis has (controller.terms);
- ``PID``: the loop moteus and ODrive ship (feed-forward ``J r''``, P, I with conditional
  integration, D on a filtered backward difference), given the true inertia, its
  bandwidth and filter the best of a grid chosen knowing the error;
- ``+ anticogging``: that PID with a cogging map measured as ODrive's firmware measures
  one (3600 positions a turn, each held by the loop, the holding torque kept, its mean
  removed), where the axis has cogging;
- ``oracle``: the law of ``+ terms`` fed the true speed, at the middle of the coming sample
  as the sampled law takes it (its observer runs on as it does);
- ``commissioned``: the whole flow a user runs, knowing nothing of the axis: ``drive
  commission``'s script against the axis (window -1 to 1 rad), its fit and the controller
  it writes (gains, inertia, friction, the terms it found started where it measured them),
  tracking the same sine (the envelope it writes left out: it is the written reference's;
  ``--commissioned-k1-share``: its observer's gain that multiple of the bandwidth written).

    python -m scripts.real_axes_bench [--duration 20] [--axes gimbal,arm] [--k1-share 1]
        [--commissioned-k1-share 1]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from drive.core.commissioning import CommissionStop, Plan
from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum, reading
from drive.core.identify import NotIdentifiable
from drive.core.identify_terms import find_terms
from drive.core.laws import TrackingGains, axis_bandwidth
from drive.core.observer import ObserverParams
from drive.core.terms import AxisTerms
from drive.runtime.commission import TERM_SHARE, commissioned_settings
from drive.settings.controller import load_settings
from drive.settings.plant import CoulombFriction, LuGreFriction, Mechanics, PlantFields
from emulator.offline.simulate import Scenario, commission_offline, plant_and_controller, simulate
from emulator.plants import plant_of
from scripts._args import parse

DT = 1e-3
BITS = 16
SETTLE_S = 2.0
FREQUENCIES = (0.1, 1.0, 5.0)
PID_BANDWIDTHS = (30.0, 50.0, 100.0, 200.0, 300.0, 500.0)
PID_FILTERS = (3.0, 10.0, math.inf)  # the derivative's low-pass, in bandwidths (inf: none)


@dataclass(frozen=True)
class RealAxis:
    model: PlantFields
    torque_limit: float
    terms: AxisTerms | None
    says: str


ARM = RealAxis(
    PlantFields(
        plant="lugre",
        inertia=2e-3,
        lugre=LuGreFriction(sigma0=1e3, sigma1=1.0, sigma2=2e-3, fc=0.02, fs=0.03, vs=0.01),
        mechanics=Mechanics(gravity_torque=0.2),
    ),
    1.0,
    AxisTerms(gravity=True),
    "J 2e-3, gravity m g l 0.2 N m, LuGre with stiction 1.5x Coulomb",
)

AXES = {
    "gimbal": RealAxis(
        PlantFields(
            plant="coulomb",
            inertia=5e-5,
            coulomb=CoulombFriction(viscous=2e-5, coulomb=1e-3),
            mechanics=Mechanics(cogging_torque=1.5e-3, cogging_periods=14),
        ),
        0.2,
        AxisTerms(cogging_periods=14),
        "J 5e-5, Coulomb 1 mN m, cogging 1.5 mN m at 14 a turn",
    ),
    "arm": ARM,
    "sticky": RealAxis(
        replace(ARM.model, lugre=replace(ARM.model.lugre, fc=0.1, fs=0.25)),
        ARM.torque_limit,
        ARM.terms,
        "the arm, its friction harsh: Coulomb 0.1 N m, breakaway 2.5x that",
    ),
    "screw": RealAxis(
        PlantFields(
            plant="coulomb",
            inertia=1e-3,
            coulomb=CoulombFriction(viscous=1e-3, coulomb=0.01),
            mechanics=Mechanics(load_torque=0.02, torque_gain=0.85),
        ),
        1.0,
        AxisTerms(load=True, torque_gain=True),
        "J 1e-3, load 0.02 N m, torque constant 15 % low",
    ),
    "flywheel": RealAxis(
        PlantFields(plant="coulomb", inertia=0.05, coulomb=CoulombFriction(viscous=1e-4, coulomb=2e-3)),
        5.0,
        None,
        "J 0.05, little friction",
    ),
    "paper": RealAxis(PlantFields(plant="lugre"), 100.0, None, "the paper's LuGre plant, J 1, 100 N m"),
}


def amplitude(axis: RealAxis, frequency: float) -> float:
    w = 2.0 * math.pi * frequency
    return min(0.4, 0.5 * axis.torque_limit / (axis.model.inertia * w * w))


def scenario(axis: RealAxis, frequency: float, duration: float, config: ControllerConfig) -> Scenario:
    """The axis at rest at 0, the sine at ``frequency``, the law of ``config``."""
    model = replace(axis.model, initial_position=0.0, initial_velocity=0.0)
    return Scenario(
        plant=model.plant,
        reference="sine",
        reference_params={"amplitude": amplitude(axis, frequency), "frequency": frequency},
        duration=duration,
        controller=config,
        encoder_bits=BITS,
        x1_0=0.0,
        x2_0=0.0,
        model=model,
    )


def law_rms(axis: RealAxis, frequency: float, duration: float, config: ControllerConfig) -> float:
    try:
        s = simulate(scenario(axis, frequency, duration, config)).series
    except Exception as exc:  # a stop of the law (a divergence it detected) is a figure too
        print(f"  ({type(exc).__name__}: {exc})")
        return math.nan
    keep = s["t"] >= SETTLE_S
    e = (s["r"] - s["x1"])[keep]
    return float(np.sqrt(np.mean(e * e)))


def config(axis: RealAxis, paper: bool, terms: bool, k1_share: float = 1.0) -> ControllerConfig:
    j, limit = axis.model.inertia, axis.torque_limit
    base = ControllerConfig(
        dt=DT,
        inertia=j,
        torque_limit=limit,
        initial="estimates",
        position_quantum=quantum(BITS),
    )
    if paper:
        return replace(base, observer=ObserverParams(k1=1.0))
    w = axis_bandwidth(DT, quantum(BITS), j, limit)
    return replace(
        base,
        observer=ObserverParams(k1=k1_share * w),
        gains=TrackingGains.from_bandwidth(w),
        terms=axis.terms if terms else None,
    )


def commissioned(axis: RealAxis) -> ControllerConfig | str:
    """The controller ``drive commission`` writes for ``axis`` (at 1 kHz, 16 bits), or why
    it wrote none."""
    settings = load_settings(None, {"encoder_bits": BITS, "rate_hz": 1.0 / DT})
    limit, window = axis.torque_limit, (-1.0, 1.0)
    model = replace(axis.model, initial_position=0.0, initial_velocity=0.0)
    try:
        script = commission_offline(model, Plan(limit, window, DT, quantum(BITS)), BITS)
        x, u = script.record()
        found = find_terms(x, u, DT, quantum(BITS), 0, TERM_SHARE * limit)
        written = commissioned_settings(
            None, {}, {}, settings, found.fit, limit, window, found, script.breakaway_torque
        )
    except (CommissionStop, NotIdentifiable) as exc:
        return f"{type(exc).__name__}: {exc}"
    controller = dict(written["controller"])
    controller.pop("envelope")
    return load_settings(
        None, {"encoder_bits": BITS, "rate_hz": 1.0 / DT, "controller": controller}
    ).controller_config()


MAP_BINS = 3600  # ODrive's anticogging map: positions a turn
MAP_HOLD = 100  # samples each position is held; its torque is read over the second half


class Pid:
    """The position loop of a drive's firmware, with an optional cogging map."""

    def __init__(self, axis: RealAxis, w: float, filter_share: float, cogging: np.ndarray | None) -> None:
        j = axis.model.inertia
        self.j, self.limit = j, axis.torque_limit
        self.kp, self.ki, self.kd = 3.0 * j * w * w, j * w**3, 3.0 * j * w
        self.share = 1.0 if math.isinf(filter_share) else min(1.0, DT * filter_share * w)
        self.cogging = cogging
        self.integral, self.speed, self.last = 0.0, 0.0, math.nan

    def __call__(self, y: float, r: float, rd: float, rdd: float) -> float:
        if self.last == self.last:
            self.speed += self.share * ((y - self.last) / DT - self.speed)
        self.last = y
        e = r - y
        torque = self.j * rdd + self.kp * e + self.ki * self.integral + self.kd * (rd - self.speed)
        if self.cogging is not None:
            torque += self.cogging[round(y % (2.0 * math.pi) / (2.0 * math.pi) * MAP_BINS) % MAP_BINS]
        if -self.limit < torque < self.limit:  # conditional integration: no wind-up
            self.integral += e * DT
        return max(-self.limit, min(self.limit, torque))


def cogging_map(axis: RealAxis) -> np.ndarray:
    """The torque the loop holds each of :data:`MAP_BINS` positions of a turn with, the mean
    removed.  ODrive reads its velocity integrator's torque; here the P term of a position
    loop holds a count's worth of torque too (13.5 N m/rad x 1e-4 rad ~ the cogging itself),
    so the torque applied is read, averaged over the hold's second half."""
    plant = plant_of(axis.model, axis.model.plant)
    pid = Pid(axis, 300.0, math.inf, None)
    q = quantum(BITS)
    held = np.empty(MAP_BINS)
    for i in range(MAP_BINS):
        p = 2.0 * math.pi * i / MAP_BINS
        plant.reset(p, 0.0)
        pid.last = math.nan  # the hold starts at rest: no derivative of the jump to it
        total = 0.0
        for k in range(MAP_HOLD):
            torque = pid(reading(plant.position, q), p, 0.0, 0.0)
            plant.step(torque, DT)
            if k >= MAP_HOLD // 2:  # at rest the torque it applies is what holds it
                total += torque
        held[i] = total / (MAP_HOLD - MAP_HOLD // 2)
    return np.asarray(held - held.mean())


def pid_rms(axis: RealAxis, frequency: float, duration: float, pid: Pid) -> float:
    plant = plant_of(axis.model, axis.model.plant)
    plant.reset(0.0, 0.0)
    q = quantum(BITS)
    a, wr = amplitude(axis, frequency), 2.0 * math.pi * frequency
    n, settle = round(duration / DT), round(SETTLE_S / DT)
    total = 0.0
    for k in range(n):
        t = k * DT
        x1 = plant.position
        r = a * math.sin(wr * t)
        torque = pid(reading(x1, q), r, a * wr * math.cos(wr * t), -a * wr * wr * math.sin(wr * t))
        if k >= settle:
            total += (r - x1) ** 2
        plant.step(torque, DT)
    return math.sqrt(total / (n - settle)) if math.isfinite(total) else math.nan


def best_pid(
    axis: RealAxis, frequency: float, duration: float, cogging: np.ndarray | None = None
) -> tuple[float, str]:
    best, said = math.inf, ""
    for w in PID_BANDWIDTHS:
        for f in PID_FILTERS:
            rms = pid_rms(axis, frequency, duration, Pid(axis, w, f, cogging))
            if rms < best:
                best, said = rms, f"w {w:g}, filter {f:g} w"
    return best, said


def oracle_rms(axis: RealAxis, frequency: float, duration: float, config: ControllerConfig) -> float:
    """The law fed the true speed at each command; its observer's own estimate goes on."""
    run = scenario(axis, frequency, duration, config)
    plant, ctrl = plant_and_controller(run)
    obs, q = ctrl.observer, quantum(BITS)
    n, settle = run.ticks, round(SETTLE_S / DT)
    total = 0.0
    for k in range(n):
        x1 = plant.position
        ctrl.observe(reading(x1, q))
        own = obs.x2hat
        # the law takes its speed as the mean over the coming sample (the sampled law,
        # docs/sampled-law.md): the true one there, to first order, under the torque held
        acceleration = plant.derivative(plant.state(), ctrl.torque)[1]
        obs.set_speed(plant.velocity + 0.5 * DT * acceleration)
        torque = ctrl.command()
        obs.set_speed(own)
        if k >= settle:
            total += (ctrl.r - x1) ** 2
        plant.step(torque, DT)
    return math.sqrt(total / (n - settle))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--axes", default=",".join(AXES))
    parser.add_argument("--k1-share", type=float, default=1.0, help="the observer's k1 over the bandwidth")
    parser.add_argument(
        "--commissioned-k1-share",
        type=float,
        default=None,
        help="the commissioned column's k1 over the bandwidth it wrote (default: the k1 written)",
    )
    args = parse(parser, argv, duration=3.0, axes="gimbal")
    print(
        "| axis | Hz | paper gains | bandwidth | + terms | oracle | best PID | (its grid point) "
        "| + anticogging | + terms / best baseline | + terms / oracle | commissioned "
        "| commissioned / best baseline |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.axes.split(","):
        axis = AXES[name]
        cogging = cogging_map(axis) if axis.model.mechanics.cogging_torque else None
        written = commissioned(axis)
        if isinstance(written, str):
            print(f"  ({name}: commissioning wrote nothing: {written})")
        elif args.commissioned_k1_share is not None:
            k1 = args.commissioned_k1_share * written.gains.alpha2 / 3.0  # alpha2 = 3 w
            written = replace(written, observer=replace(written.observer, k1=k1))
        for f in FREQUENCIES:
            paper = law_rms(axis, f, args.duration, config(axis, True, False))
            ours = config(axis, False, True, args.k1_share)
            plain = law_rms(axis, f, args.duration, config(axis, False, False, args.k1_share))
            terms = law_rms(axis, f, args.duration, ours) if axis.terms else plain
            oracle = oracle_rms(axis, f, args.duration, ours)
            pid, where = best_pid(axis, f, args.duration)
            mapped = best_pid(axis, f, args.duration, cogging)[0] if cogging is not None else math.nan
            baseline = min(pid, mapped) if cogging is not None else pid
            flow = math.nan if isinstance(written, str) else law_rms(axis, f, args.duration, written)
            print(
                f"| {name} | {f:g} | {paper:.3g} | {plain:.3g} | {terms:.3g} | {oracle:.3g} | {pid:.3g} | "
                f"{where} | {'-' if cogging is None else f'{mapped:.3g}'} | {terms / baseline:.2f} | "
                f"{terms / oracle:.2f} | {flow:.3g} | {flow / baseline:.2f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
