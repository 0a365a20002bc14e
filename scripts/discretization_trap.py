"""The discretisation trap of the design notes, measured.

    python -m scripts.discretization_trap [--duration S] [--rate HZ]

Runs the LuGre chirp closed loop three ways for k1 in {1, 3, 7}: the continuous-time loop
(stiff solver, the reference), the product's sampled observer, and forward Euler of the
paper's integral states (x2I, th1I, th2I), and prints the final estimates.  The forward
Euler variant lives here only, as evidence; the package never uses it.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace

from drive.core.controller import ControllerConfig
from drive.core.observer import (
    FrictionObserver,
    ObserverParams,
    ObserverState,
    integral_states,
    log_cosh,
)
from emulator.offline.simulate import Scenario, plant_and_controller
from scripts._args import parse


class ForwardEulerIntegralObserver(FrictionObserver):
    """Proposition 1 with its integral states stepped by forward Euler (the trap)."""

    __slots__ = ("th1i", "th2i", "x2i", "y")

    def reset(self, state: ObserverState) -> None:
        super().reset(state)
        self.y = 0.0  # position relative to the start; the offset cancels in x2I
        self.x2i, self.th1i, self.th2i = integral_states(self.params, state, 0.0)

    def update(self, dy: float, u: float, dt: float) -> None:
        k1, v = self.k1, self.vartheta
        xh = self.x2hat
        th = math.tanh(v * xh)
        dx2i = -(self.theta1_hat + k1) * xh - self.theta2_hat * th + u
        self.th1i += dt * v / k1 * xh * (dx2i + k1 * xh)
        self.th2i += dt * v / k1 * th * (dx2i + k1 * xh)
        self.x2i += dt * dx2i
        self.y += dy
        self.set_speed(self.x2i + k1 * self.y)
        xh = self.x2hat
        self.theta1_hat = self.th1i - v / (2.0 * k1) * xh * xh
        self.theta2_hat = self.th2i - log_cosh(v * xh) / k1


def run_sampled(scenario: Scenario, forward_euler: bool) -> tuple[float, float]:
    plant, ctrl = plant_and_controller(scenario)
    if forward_euler:
        ctrl.observer = ForwardEulerIntegralObserver(scenario.controller.observer)
    dt = scenario.controller.dt
    for _ in range(scenario.ticks):
        plant.step(ctrl.step(plant.position), dt)
    return ctrl.observer.theta1_hat, ctrl.observer.theta2_hat


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    args = parse(parser, argv, duration=2.0)
    from emulator.offline.continuous import solve_continuous

    print(f"LuGre plant, chirp, {args.duration:g} s, sampled at {args.rate:g} Hz; final th1hat, th2hat")
    print("| k1 | continuous time | this update | forward Euler of integral states |")
    print("|---|---|---|---|")
    for k1 in (1.0, 3.0, 7.0):
        base = ControllerConfig(observer=ObserverParams(k1=k1), law="paper")
        sc = Scenario(plant="lugre", duration=args.duration, controller=replace(base, dt=1.0 / args.rate))
        ct = solve_continuous(sc)
        good = run_sampled(sc, forward_euler=False)
        bad = run_sampled(sc, forward_euler=True)
        print(
            f"| {k1:g} | {ct['theta1_hat'][-1]:.4f}, {ct['theta2_hat'][-1]:.4f} "
            f"| {good[0]:.4f}, {good[1]:.4f} | {bad[0]:.4f}, {bad[1]:.4f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
