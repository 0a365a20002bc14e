"""Motor drive control over CAN with adaptive friction compensation without velocity measurement.

The public names, stable from one release to the next (each is loaded when first used,
so ``import drive`` stays light for the command line):

- the numerical core, offline on your own data: :class:`AdaptiveController`,
  :class:`ControllerConfig`, :class:`FrictionObserver`, :class:`ObserverParams`,
  :class:`ObserverState`, :class:`TrackingGains`, :func:`make_reference`;
- the loop on your own python-can bus: :class:`Loop`, with :class:`DriveSettings` and
  :func:`load_settings`; how a run went: :class:`RunSummary` (one :class:`AxisSummary`
  per axis where there are several);
- an unknown axis measured on your bus, and the settings to run it written:
  :func:`commission`, what it found :class:`Commissioned`;
- a traffic log as arrays: :func:`read_log`, :class:`LoggedRun`;
- what it raises: :class:`DriveError`, the root of everything it raises on purpose;
  :class:`ConfigError` (a file, key or value; also a ``ValueError``), :class:`SafetyFault`
  (the loop stopped the drives), :class:`BusError` (the bus cannot be opened or failed;
  also a ``ConnectionError``) and its :class:`BusFault` (during a run), :class:`UsageError`
  (called against its contract).

The emulated drive, for your own tests, is a python-can interface:
``can.Bus(interface="emulator")`` (see :mod:`emulator.bus.canbus`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from drive.base.version import VERSION

__version__ = VERSION

_PUBLIC = {
    "AdaptiveController": "drive.core.controller",
    "ControllerConfig": "drive.core.controller",
    "FrictionObserver": "drive.core.observer",
    "ObserverParams": "drive.core.observer",
    "ObserverState": "drive.core.observer",
    "TrackingGains": "drive.core.laws",
    "make_reference": "drive.core.reference",
    "Loop": "drive.api",
    "read_log": "drive.api",
    "commission": "drive.api",
    "Commissioned": "drive.runtime.commission",
    "LoggedRun": "drive.tuning.traffic",
    "RunSummary": "drive.runtime.stats",
    "AxisSummary": "drive.runtime.axis",
    "DriveSettings": "drive.settings.controller",
    "load_settings": "drive.settings.controller",
    "DriveError": "drive.errors",
    "ConfigError": "drive.errors",
    "BusError": "drive.errors",
    "UsageError": "drive.errors",
    "SafetyFault": "drive.errors",
    "BusFault": "drive.runtime.port",
}

__all__ = [  # as _PUBLIC: a literal, so that linters and type checkers read it
    "AdaptiveController",
    "AxisSummary",
    "BusError",
    "BusFault",
    "Commissioned",
    "ConfigError",
    "ControllerConfig",
    "DriveError",
    "DriveSettings",
    "FrictionObserver",
    "LoggedRun",
    "Loop",
    "ObserverParams",
    "ObserverState",
    "RunSummary",
    "SafetyFault",
    "TrackingGains",
    "UsageError",
    "__version__",
    "commission",
    "load_settings",
    "make_reference",
    "read_log",
]

if TYPE_CHECKING:
    from drive.api import Loop, commission, read_log
    from drive.core.controller import AdaptiveController, ControllerConfig
    from drive.core.laws import TrackingGains
    from drive.core.observer import FrictionObserver, ObserverParams, ObserverState
    from drive.core.reference import make_reference
    from drive.errors import BusError, BusFault, ConfigError, DriveError, SafetyFault, UsageError
    from drive.runtime.axis import AxisSummary
    from drive.runtime.commission import Commissioned
    from drive.runtime.stats import RunSummary
    from drive.settings.controller import DriveSettings, load_settings
    from drive.tuning.traffic import LoggedRun


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'drive' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
