"""Regenerate the paper's Figures 1 to 8 and a table of final estimates and error norms.

    python -m scripts.reproduce_paper OUTDIR [--duration S] [--no-continuous]

LuGre plant (Table 1), vartheta = 100, alpha1 = alpha2 = 100, k1 in {1, 3, 7},
x1(0) = 0.1, x2(0) = 0.5, the paper's initial conditions, the sampled loop at 1 kHz.
Figures 1-5: the chirp r = cos(0.01 t^2) over 150 s; Figures 6-8: the step plus delayed
ramp.  With scipy installed the table also lists the continuous-time loop (stiff solver)
beside the sampled one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from drive.core.controller import ControllerConfig
from drive.core.observer import ObserverParams
from drive.plotting import pyplot
from drive.settings.plant import LuGreFriction
from emulator.offline.simulate import Scenario, SimulationResult, ideal_torque, simulate
from scripts._args import parse

GAINS = (1.0, 3.0, 7.0)
TRUE = LuGreFriction()


def run_all(reference: str, duration: float) -> dict[float, SimulationResult]:
    return {
        k1: simulate(
            Scenario(
                plant="lugre",
                reference=reference,
                duration=duration,
                controller=ControllerConfig(observer=ObserverParams(k1=k1), law="paper"),
            )
        )
        for k1 in GAINS
    }


def figure(
    plt: Any,
    out: Path,
    name: str,
    title: str,
    panels: list[tuple[str, Any, float]],
    runs: dict[float, SimulationResult],
    every: int,
) -> Path:
    """One PNG; each panel is (title, curves of a run, start of the time window as a fraction)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4))
    axes = np.atleast_1d(axes)
    for ax, (label, fn, start) in zip(axes, panels, strict=True):
        for i, (k1, res) in enumerate(runs.items()):
            s = res.series
            window = s["t"] >= start * res.scenario.duration
            t = s["t"][window][::every]
            for curve_label, values, style in fn(s, res):
                if curve_label is not None and i > 0:
                    continue  # a curve common to all runs (r, x2 of the first run) is drawn once
                ax.plot(
                    t,
                    values[window][::every],
                    style,
                    lw=0.8,
                    label=curve_label or f"k1 = {k1:g}",
                )
        ax.set_title(label + (f" (last {100 - 100 * start:.0f} %)" if start else ""), fontsize=10)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = out / f"{name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def make_figures(
    out: Path, chirp: dict[float, SimulationResult], step: dict[float, SimulationResult]
) -> list[Path]:
    plt = pyplot()
    every = 10

    def error(s: Any, _: Any) -> Any:
        return [(None, s["r"] - s["x1"], "-")]

    def speed_error(s: Any, _: Any) -> Any:
        return [(None, s["x2"] - s["x2hat"], "-")]

    def control_error(s: Any, r: Any) -> Any:
        return [(None, s["torque"] - ideal_torque(r), "-")]

    tracking = [
        ("r and x1", lambda s, _: [("r", s["r"], "k-"), (None, s["x1"], "--")], 0.0),
        ("tracking error r - x1", error, 0.0),
        ("tracking error r - x1", error, 0.8),
    ]
    speed = [
        ("x2 and x2hat", lambda s, _: [("x2", s["x2"], "k-"), (None, s["x2hat"], "--")], 0.0),
        ("observer error x2 - x2hat", speed_error, 0.0),
        ("observer error x2 - x2hat", speed_error, 0.8),
    ]
    params = [
        ("th1hat - sigma2", lambda s, _: [(None, s["theta1_hat"] - TRUE.sigma2, "-")], 0.0),
        ("th2hat - Fc", lambda s, _: [(None, s["theta2_hat"] - TRUE.fc, "-")], 0.0),
    ]
    control = [
        ("control u [N m]", lambda s, _: [(None, s["torque"], "-")], 0.0),
        ("u - u* (eq. 21)", control_error, 0.0),
        ("u - u* (eq. 21)", control_error, 0.8),
    ]
    pe = [
        (
            "lambda_min of the 2 s window of phi phi^T",
            lambda s, _: [(None, s["excitation"], "-")],
            0.0,
        )
    ]
    specs = [
        ("fig1", "Fig. 1: position tracking, chirp", tracking, chirp),
        ("fig2", "Fig. 2: speed observer, chirp", speed, chirp),
        ("fig3", "Fig. 3: parameter estimation errors, chirp", params, chirp),
        ("fig4", "Fig. 4: control, chirp", control, chirp),
        ("fig5", "Fig. 5: excitation (Assumption 1), chirp", pe, chirp),
        ("fig6", "Fig. 6: position tracking, step plus ramp", tracking, step),
        ("fig7", "Fig. 7: speed observer, step plus ramp", speed, step),
        ("fig8", "Fig. 8: control, step plus ramp", control, step),
    ]
    return [figure(plt, out, name, title, panels, runs, every) for name, title, panels, runs in specs]


def table(runs: dict[str, dict[float, SimulationResult]], continuous: bool) -> str:
    head = "| reference | k1 | th1hat | th2hat | rms e | max e | rms x2 err | max abs u |" + (
        " th1hat (CT) | th2hat (CT) | rms e (CT) |" if continuous else ""
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for reference, by_gain in runs.items():
        for k1, res in by_gain.items():
            s = res.summary()
            row = (
                f"| {reference} | {k1:g} | {s['theta1_hat']:.4f} | {s['theta2_hat']:.4f} "
                f"| {s['rms_tracking_error']:.3e} | {s['max_tracking_error']:.3e} "
                f"| {s['rms_velocity_error']:.3e} | {s['max_abs_torque']:.1f} |"
            )
            if continuous:
                from emulator.offline.continuous import solve_continuous

                ct = solve_continuous(res.scenario)
                tail = ct["t"] >= 0.8 * res.scenario.duration
                e = (ct["r"] - ct["x1"])[tail]
                row += (
                    f" {ct['theta1_hat'][-1]:.4f} | {ct['theta2_hat'][-1]:.4f} "
                    f"| {float(np.sqrt(np.mean(e * e))):.3e} |"
                )
            lines.append(row)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("outdir")
    parser.add_argument("--duration", type=float, default=150.0, help="chirp length (default 150 s)")
    parser.add_argument("--step-duration", type=float, default=60.0, help="step-ramp length (default 60 s)")
    parser.add_argument("--no-continuous", action="store_true", help="skip the stiff-solver columns")
    args = parse(parser, argv, duration=2.0, step_duration=2.0)
    out = Path(args.outdir)
    out.mkdir(parents=True, exist_ok=True)
    chirp = run_all("chirp", args.duration)
    step = run_all("step-ramp", args.step_duration)
    try:
        import scipy  # noqa: F401

        continuous = not args.no_continuous
    except ImportError:
        continuous = False
    md = table({"chirp": chirp, "step-ramp": step}, continuous)
    (out / "table.md").write_text(md)
    print(md)
    try:
        for path in make_figures(out, chirp, step):
            print(path)
    except ImportError as exc:
        print(f"no figures: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
