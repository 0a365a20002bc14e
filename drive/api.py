"""The loop on your own python-can bus, and a traffic log read into arrays.

:class:`Loop` is what ``drive run`` does, for a program that holds the bus itself::

    with Loop(bus, {"controller": {"k1": 7.0}}) as loop:  # the drives set up and enabled
        loop.run(seconds=5.0)
    print(loop.summary().theta2_hat)  # after the safe stop

Leaving the ``with`` block, by its end, an exception or Ctrl-C, sends zero torque and
Disable to every drive and waits for each to say it is disabled.  A fault the loop detects
(a drive fault, a second sender, silence, a dead bus) is raised from :meth:`Loop.run` as
:class:`~drive.errors.SafetyFault` or :class:`~drive.runtime.port.BusFault`, after which
the block's exit stops the drives the same way.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import can

from drive.base.bus import is_emulated, is_lockstep
from drive.core.observer import ObserverState
from drive.errors import UsageError
from drive.runtime.axis import Axis
from drive.runtime.live import LiveView
from drive.runtime.run import Run, make_axes, make_loop
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import TrafficLog
from drive.settings.controller import DriveSettings, load_settings
from drive.tuning.traffic import LoggedRun
from drive.tuning.tune import online_settings

if TYPE_CHECKING:
    from drive.runtime.commission import Commissioned

Settings = DriveSettings | Mapping[str, Any] | str | Path | None


def _say(text: str) -> None:
    print(f"drive: {text}", file=sys.stderr, flush=True)


def settings_of(settings: Settings) -> DriveSettings:
    """``settings`` as :class:`DriveSettings`: itself, a mapping of the YAML file's keys,
    a YAML file's path, or ``None`` for the defaults; checked as ``drive run`` checks them."""
    if isinstance(settings, DriveSettings):
        return settings
    if settings is None or isinstance(settings, str | Path):
        return load_settings(settings)
    return load_settings(None, dict(settings), overrides_where="settings")


class Loop:
    """The controller of every configured axis on ``bus`` (a ``can.BusABC`` you opened and
    will shut down).  ``log``: a traffic log file, its format by the suffix (as
    ``--log``); ``stop``: an event that ends :meth:`run` with a safe stop when set (from
    another thread or a signal handler).  One :meth:`run` per loop."""

    def __init__(
        self,
        bus: can.BusABC,
        settings: Settings = None,
        *,
        log: str | Path | None = None,
        stop: threading.Event | None = None,
        foxglove: str | None = None,
    ) -> None:
        """``foxglove``: ``HOST:PORT`` to serve the run live (as ``--foxglove``; default the
        settings' ``log.foxglove``)."""
        s = settings_of(settings)
        self.settings = s = s.in_lockstep() if is_lockstep(bus) else s
        s.require_stated(is_emulated(bus))
        self.axes: list[Axis] = make_axes(s)
        fd = any(a.profile.fd for a in self.axes)
        traffic = TrafficLog(log, fd=fd, lockstep=is_lockstep(bus)) if log is not None else None
        source = str(settings) if isinstance(settings, str | Path) else "settings"
        address = foxglove or s.log.foxglove
        live = (
            None
            if address is None
            else LiveView.serve(address, self.axes, s.dt, _say, _say, s.log.foxglove_idle)
        )
        loop = make_loop(s, bus, self.axes, s.codec.telemetry, traffic, stop or threading.Event())
        self._run = Run(s, loop, log=traffic, source=source, live=live)
        self._ran = False

    def __enter__(self) -> Loop:
        self._run.__enter__()
        return self

    def run(self, seconds: float | None = None) -> None:
        """Run for ``seconds`` (default: the settings' ``duration_s``, else until ``stop``)."""
        if self._ran:
            raise UsageError("Loop.run: one run per loop (the drive's time goes on between runs)")
        self._ran = True
        s = self.settings
        seconds = s.duration_s if seconds is None else seconds
        self._run.run(None if seconds is None else round(seconds * s.rate_hz))

    def estimates(self) -> dict[str, ObserverState]:
        """Each axis's observer estimates now: speed (rad/s), viscous and Coulomb friction."""
        return {axis.name: axis.ctrl.observer.state for axis in self.axes}

    def summary(self) -> RunSummary:
        """What ``drive run --json`` prints: timings, what was refused or lost, estimates;
        after the block, the traffic log's count of frames (what the file holds)."""
        return self._run.summary()

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._run.__exit__(kind, exc, tb)


def read_log(path: str | Path, settings: Settings = None, axis: str | None = None) -> LoggedRun:
    """A traffic log as arrays, one entry per position the controller observed
    (:class:`~drive.tuning.traffic.LoggedRun`), of ``axis`` (default: the first); any
    profile.  ``settings``: the run's (default: its run record beside the log, else
    ``controller.yaml`` beside it, else the defaults)."""
    p = Path(path)
    run = online_settings(p, None if settings is None else settings_of(settings))
    return run.read(axis)


def commission(
    bus: can.BusABC,
    settings: Mapping[str, Any] | str | Path | None = None,
    *,
    torque_limit: float,
    window: tuple[float, float],
    out: str | Path = "commissioned.yaml",
    log: str | Path = "commission.blf",
    stop: threading.Event | None = None,
) -> Commissioned:
    """``drive commission`` on ``bus`` (a ``can.BusABC`` you opened and will shut down):
    the axis of ``settings`` (a mapping of the YAML file's keys, or its path) measured
    within ``window`` (rad) at up to ``torque_limit`` (N m); the settings to run it written
    to ``out``, the traffic it was measured from to ``log``.  What it found, or why it
    stopped (``error``; nothing written then), is the returned
    :class:`~drive.runtime.commission.Commissioned`."""
    from drive.runtime.commission import commission as run_commission

    path = str(settings) if isinstance(settings, str | Path) else None
    overrides = dict(settings) if isinstance(settings, Mapping) else {}
    return run_commission(
        path,
        overrides,
        {},
        torque_limit,
        window,
        Path(out),
        Path(log),
        stop or threading.Event(),
        bus=bus,
    )
