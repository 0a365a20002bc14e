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
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import can

from drive.base.bus import is_emulated, is_lockstep
from drive.core.observer import ObserverState
from drive.errors import UsageError
from drive.runtime.axis import Axis
from drive.runtime.live import LiveView
from drive.runtime.run import Run, bus_axes, make_axes, make_buses_loop, make_loop
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import TrafficLog
from drive.settings.buses import BusPlan, buses_of, recorded, several_buses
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


def _plans(settings: Settings, buses: list[can.BusABC]) -> list[BusPlan]:
    """One bus's settings, or (several buses) each bus's of ``buses:`` in the settings."""
    if len(buses) == 1:
        return [BusPlan("bus0", settings_of(settings))]
    if isinstance(settings, str | Path):
        plans = several_buses(settings, {}) or []
    elif isinstance(settings, Mapping):
        plans = buses_of(dict(settings), "settings")
    else:
        plans = []
    if len(plans) != len(buses):
        raise UsageError(
            f"Loop: {len(buses)} buses, and the settings name {len(plans)} under buses: expected "
            "one bus for each entry, in their order"
        )
    return plans


class Loop:
    """The controller of every configured axis on ``bus`` (a ``can.BusABC`` you opened and
    will shut down), or on several buses (a list of them, one for each entry of the
    settings' ``buses:``, in order; each entry's ``bus:`` is then not opened).  ``log``: a
    traffic log file, its format by the suffix (as ``--log``); ``stop``: an event that
    ends :meth:`run` with a safe stop when set (from another thread or a signal handler).
    One :meth:`run` per loop."""

    def __init__(
        self,
        bus: can.BusABC | Sequence[can.BusABC],
        settings: Settings = None,
        *,
        log: str | Path | None = None,
        stop: threading.Event | None = None,
        foxglove: str | None = None,
    ) -> None:
        """``foxglove``: ``HOST:PORT`` to serve the run live (as ``--foxglove``; default the
        settings' ``log.foxglove``)."""
        buses = [bus] if isinstance(bus, can.BusABC) else list(bus)
        lockstep = all(is_lockstep(b) for b in buses)
        plans = _plans(settings, buses)
        if lockstep:
            plans = [BusPlan(p.name, p.settings.in_lockstep()) for p in plans]
        for plan, b in zip(plans, buses, strict=True):
            plan.settings.require_stated(is_emulated(b))
        self.settings = s = plans[0].settings
        per_bus = [make_axes(s)] if len(buses) == 1 else bus_axes(plans)
        self.axes: list[Axis] = [a for on_bus in per_bus for a in on_bus]
        fd = any(a.profile.fd for a in self.axes)
        traffic = TrafficLog(log, fd=fd, lockstep=lockstep) if log is not None else None
        source = str(settings) if isinstance(settings, str | Path) else "settings"
        address = foxglove or s.log.foxglove
        live = (
            None
            if address is None
            else LiveView.serve(address, self.axes, s.dt, _say, _say, s.log.foxglove_idle)
        )
        stop = stop or threading.Event()
        loop = (
            make_loop(s, buses[0], self.axes, s.codec.telemetry, traffic, stop)
            if len(buses) == 1
            else make_buses_loop(plans, buses, per_bus, traffic, stop)
        )
        keys = recorded(plans) if len(buses) > 1 else None
        self._run = Run(s, loop, log=traffic, source=source, live=live, recorded=keys)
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
    ``controller.yaml`` beside it, else the defaults).  Of a run on several buses, ``axis``
    is named by its bus (``left.node1``)."""
    p = Path(path)
    config = (
        str(settings)
        if isinstance(settings, str | Path)
        else None
        if settings is None
        else settings_of(settings)
    )
    run = online_settings(p, config, axis=axis)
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
