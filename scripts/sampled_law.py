"""Which discretisation of eq. (22) to run, by measurement (docs/sampled-law.md).

    python -m scripts.sampled_law [--duration 150] [--json]

Offline, against the continuous-time loop (stiff solver): RMS tracking error over the
last 20 % of the run and the final estimates, for

- ``paper``: eq. (22) at the sample, as the continuous-time law reads;
- ``instant``: eq. (22) at the sample, with the observer's speed taken back half a
  sample to the sample instant (a candidate, not taken);
- ``sampled``: eq. (22) at the middle of the held sample (the default);

then the sampled law with the command landing ``d`` samples after the sample it answers
(a transport delay; a fractional ``d`` is a command that arrives part-way through a
sample, as on a real bus).  The drive reports the torque it held over each sample, so the
observer is fed the mean torque of the sample.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from drive.core.controller import AdaptiveController, ControllerConfig
from drive.core.encoder import counts_to_position, position_to_counts, quantum
from drive.core.hydraulic_observer import HydraulicCoefficients
from drive.core.observer import ObserverParams
from drive.core.reference import make_reference
from emulator.offline.simulate import Scenario
from emulator.plants import make_plant
from scripts._args import parse

CASES: dict[str, dict[str, Any]] = {
    "LuGre, k1 = 1, 1 kHz": {"k1": 1.0},
    "LuGre, k1 = 3, 1 kHz": {"k1": 3.0},
    "LuGre, k1 = 7, 1 kHz": {"k1": 7.0},
    "LuGre, k1 = 7, 2 kHz": {"k1": 7.0, "rate": 2000.0},
    "LuGre, k1 = 7, 4 kHz": {"k1": 7.0, "rate": 4000.0},
    "LuGre, k1 = 7, 1 kHz, 14-bit encoder": {"k1": 7.0, "bits": 14},
    "Coulomb, k1 = 7, 1 kHz": {"k1": 7.0, "plant": "coulomb"},
    "hydraulic, k1 = 3, 1 kHz": {"k1": 3.0, "plant": "hydraulic"},
    "LuGre, k1 = 7, step-ramp": {"k1": 7.0, "reference": "step-ramp"},
}
DELAYS = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 5.0)


class InstantLaw(AdaptiveController):
    """Eq. (22) at the sample, the speed taken back to the sample instant."""

    def command(self) -> float:
        obs = self.observer
        r, rd, rdd = self.reference(self.sample * self.dt)
        self.r = r
        held = obs.x2hat
        obs.set_speed(held - 0.5 * self.dt * obs.acceleration(self.torque / self.inertia))
        try:
            torque = self.inertia * self.law(obs, self.position, r, rd, rdd)
        finally:
            obs.set_speed(held)
        self.torque = self.as_sent(max(-self.limit, min(self.limit, torque)))
        return self.torque


def scenario(case: dict[str, Any], duration: float, law: str = "sampled") -> Scenario:
    plant = case.get("plant", "lugre")
    config = ControllerConfig(
        dt=1.0 / case.get("rate", 1000.0),
        observer=ObserverParams(k1=case["k1"]),
        hydraulic=HydraulicCoefficients() if plant == "hydraulic" else None,
        law=law,  # type: ignore[arg-type]
        # as the controller runs on a bus: the observer held in each count's cell
        position_quantum=quantum(case["bits"]) if case.get("bits") else None,
    )
    return Scenario(
        plant=plant,
        reference=case.get("reference", "chirp"),
        duration=duration,
        controller=config,
        encoder_bits=case.get("bits"),
    )


def run(sc: Scenario, instant: bool = False, delay: float = 0.0, oracle: bool = False) -> dict[str, float]:
    """The offline loop; the command answering sample ``k`` lands ``delay`` samples later.
    ``oracle``: the law is fed the plant's true speed at the sample (only a simulation
    knows it), the observer left as it is."""
    plant = make_plant(sc.plant)
    plant.reset(sc.x1_0, sc.x2_0)
    cls = InstantLaw if instant else AdaptiveController
    ctrl = cls(sc.controller, make_reference(sc.reference, **sc.reference_params))
    dt, bits = sc.controller.dt, sc.encoder_bits
    whole, part = int(delay), delay - int(delay)
    sent: list[float] = []
    applied = 0.0
    t_, r_, x1_ = [], [], []
    for k in range(sc.ticks):
        x1 = plant.position
        y = x1 if bits is None else counts_to_position(position_to_counts(x1, bits), bits)
        ctrl.observe(y, 1, None if k == 0 else applied)
        if oracle:
            held = ctrl.observer.x2hat
            ctrl.observer.set_speed(plant.velocity)
            sent.append(ctrl.command())
            ctrl.observer.set_speed(held)
        else:
            sent.append(ctrl.command())
        t_.append(k * dt)
        r_.append(ctrl.r)
        x1_.append(x1)
        new = sent[k - whole] if k >= whole else 0.0
        old = sent[k - whole - 1] if k > whole else 0.0
        if part:
            plant.step(old, part * dt)
            plant.step(new, (1.0 - part) * dt)
        else:
            plant.step(new, dt)
        applied = part * old + (1.0 - part) * new  # the mean torque the drive reports
    t, r, x = np.asarray(t_), np.asarray(r_), np.asarray(x1_)
    tail = t >= 0.8 * t[-1]
    return {
        "rms_tracking_error": float(np.sqrt(np.mean((r - x)[tail] ** 2))),
        "theta1_hat": ctrl.observer.theta1_hat,
        "theta2_hat": ctrl.observer.theta2_hat,
    }


def continuous(sc: Scenario) -> dict[str, float]:
    from emulator.offline.continuous import solve_continuous

    s = solve_continuous(sc)
    tail = s["t"] >= 0.8 * s["t"][-1]
    return {
        "rms_tracking_error": float(np.sqrt(np.mean((s["r"] - s["x1"])[tail] ** 2))),
        "theta1_hat": float(s["theta1_hat"][-1]),
        "theta2_hat": float(s["theta2_hat"][-1]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--json", action="store_true")
    args = parse(parser, argv, duration=2.0)
    laws: dict[str, dict[str, Any]] = {}
    for name, case in CASES.items():
        sampled = scenario(case, args.duration)
        laws[name] = {
            "paper": run(scenario(case, args.duration, "paper")),
            "instant": run(sampled, instant=True),
            "sampled": run(sampled),
            "continuous": continuous(sampled) if case.get("bits") is None else None,
        }
    lugre = scenario(CASES["LuGre, k1 = 7, 1 kHz"], args.duration)
    delays = {d: run(lugre, delay=d) for d in DELAYS}
    oracle = run(scenario(CASES["LuGre, k1 = 7, 1 kHz"], args.duration, "paper"), oracle=True)
    if args.json:
        print(
            json.dumps(
                {"laws": laws, "delays": {str(d): v for d, v in delays.items()}, "oracle": oracle}, indent=2
            )
        )
        return 0
    print(f"RMS tracking error over the last 20 % of {args.duration:g} s [rad], final th1hat / th2hat")
    print("| case | paper | instant | sampled | continuous time | sampled / continuous |")
    print("|---|---|---|---|---|---|")
    for name, v in laws.items():
        c = v["continuous"]
        cells = [
            f"{v[k]['rms_tracking_error']:.3e} ({v[k]['theta1_hat']:.4f} / {v[k]['theta2_hat']:.4f})"
            for k in ("paper", "instant", "sampled")
        ]
        ref = (
            "-"
            if c is None
            else f"{c['rms_tracking_error']:.3e} ({c['theta1_hat']:.4f} / {c['theta2_hat']:.4f})"
        )
        ratio = "-" if c is None else f"{v['sampled']['rms_tracking_error'] / c['rms_tracking_error']:.2f}"
        print(f"| {name} | " + " | ".join(cells) + f" | {ref} | {ratio} |")
    print(
        f"\nThe paper's law fed the plant's true speed at the sample (LuGre, k1 = 7, 1 kHz): "
        f"{oracle['rms_tracking_error']:.3e} rad rms"
    )
    base = delays[0.0]["rms_tracking_error"]
    print()
    print("Sampled law, LuGre, k1 = 7, 1 kHz, the command landing d samples after its sample:")
    print("| d [samples] | rms e [rad] | / no delay | th1hat | th2hat |")
    print("|---|---|---|---|---|")
    for d, v in delays.items():
        e = v["rms_tracking_error"]
        print(f"| {d:g} | {e:.3e} | {e / base:.2f} | {v['theta1_hat']:.4f} | {v['theta2_hat']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
