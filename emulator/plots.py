"""Plots of closed-loop runs (matplotlib is the optional ``plots`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drive.plotting import pyplot


def plot_run(series: dict[str, np.ndarray], out: Path, title: str = "") -> list[Path]:
    """One overview figure of a run: tracking, speed, estimates, torque."""
    plt = pyplot()
    t = series["t"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, series["r"], label="r")
    ax[0].plot(t, series["x1"], "--", label="x1")
    ax[0].set_ylabel("position [rad]")
    ax[1].plot(t, series["x2"], label="x2")
    ax[1].plot(t, series["x2hat"], "--", label="x2hat")
    ax[1].set_ylabel("speed [rad/s]")
    ax[2].plot(t, series["theta1_hat"], label="theta1_hat")
    ax[2].plot(t, series["theta2_hat"], label="theta2_hat")
    ax[2].set_ylabel("estimates")
    ax[3].plot(t, series["torque"])
    ax[3].set_ylabel("torque [N m]")
    ax[3].set_xlabel("t [s]")
    for a in ax[:3]:
        a.legend(loc="upper right")
    for a in ax:
        a.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "run.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
