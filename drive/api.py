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

import threading
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import can

from drive.core.observer import ObserverState
from drive.errors import DriveError, UsageError
from drive.runtime.app import loop_summary, make_axes, make_loop, start_drives, stop_drives
from drive.runtime.axis import Axis
from drive.runtime.clocks import make_clock
from drive.runtime.record import Recorder
from drive.runtime.stats import RunSummary
from drive.runtime.traffic_log import TrafficLog
from drive.settings.controller import DriveSettings, load_settings
from drive.tuning.traffic import LoggedRun
from drive.tuning.tune import online_settings

Settings = DriveSettings | Mapping[str, Any] | str | Path | None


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
    ) -> None:
        self.settings = s = settings_of(settings)
        codec = s.codec
        self.axes: list[Axis] = make_axes(s, codec)
        self._log = TrafficLog(log) if log is not None else None
        source = str(settings) if isinstance(settings, str | Path) else "settings"
        self._recorder = Recorder(self._log.path, s, source) if self._log is not None else None
        self._loop = make_loop(s, bus, self.axes, codec.telemetry, self._log, stop or threading.Event())
        self._clock = make_clock(
            s.clock, s.dt, s.feedback_timeout_ticks, s.enable_timeout_s, s.feedback_wait_s
        )
        self._ran = False
        self._closed = False
        self._reason = "not started"
        self._error: str | None = None

    def __enter__(self) -> Loop:
        try:
            start_drives(self._loop, self.settings)
            if self._recorder is not None:
                self._recorder.started(self.axes)
        except BaseException as exc:  # no __exit__ follows a failed __enter__: stop here
            self.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._reason = "enabled"
        return self

    def run(self, seconds: float | None = None) -> None:
        """Run for ``seconds`` (default: the settings' ``duration_s``, else until ``stop``)."""
        if self._ran:
            raise UsageError("Loop.run: one run per loop (the drive's time goes on between runs)")
        self._ran = True
        s = self.settings
        seconds = s.duration_s if seconds is None else seconds
        ticks = None if seconds is None else round(seconds * s.rate_hz)
        try:
            self._clock.run(self._loop, ticks)
        except DriveError as exc:
            self._reason = self._error = str(exc)
            raise
        self._reason = "stopped" if self._loop.stop.is_set() else "duration reached"

    def estimates(self) -> dict[str, ObserverState]:
        """Each axis's observer estimates now: speed (rad/s), viscous and Coulomb friction."""
        return {axis.name: axis.ctrl.observer.state for axis in self.axes}

    def summary(self) -> RunSummary:
        """What ``drive run --json`` prints: timings, what was refused or lost, estimates;
        after the block, the traffic log's count of frames (what the file holds)."""
        out = loop_summary(self._loop, self._reason, self._error)
        if self._log is not None and self._closed:
            out.log_file = str(self._log.path)
            out.log_frames = self._log.logged
            if self._log.error is not None:
                out.log_unlogged_frames = self._log.unlogged
        return out

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is not None and self._error is None:
            self._reason = self._error = f"{kind.__name__}: {exc}"
        try:
            note = stop_drives(self._loop)
            if note:
                self._reason += f"; {note}"
            if self._recorder is not None:
                self._recorder.ended(self.axes, self._reason)
        finally:
            if self._log is not None:
                self._log.close()
                self._closed = True


def read_log(path: str | Path, settings: Settings = None, axis: str | None = None) -> LoggedRun:
    """A traffic log as arrays, one entry per position the controller observed
    (:class:`~drive.tuning.traffic.LoggedRun`), of ``axis`` (default: the first); any
    profile.  ``settings``: the run's (default: its run record beside the log, else
    ``controller.yaml`` beside it, else the defaults)."""
    p = Path(path)
    run = online_settings(p, None if settings is None else settings_of(settings))
    return run.read(axis)
