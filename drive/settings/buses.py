"""``drive run`` on several buses: a settings file with ``buses:``, one loop over them all.

Each entry of ``buses`` is one bus's settings (its ``bus:``, its profile and the profile's
section, its ``node_id`` or ``axes``, an optional ``name``), laid over the file's other
keys, which every bus shares; the command line's keys go over both.  What one loop ticks
at one pace is the file's alone (the rate, the clock, the duration, the feedback's
timeouts, the log, the real-time set-up): an entry that sets one is refused, as is a bus
named twice (its interface and channel) and a name given twice.  An emulator settings
file has the same shape (:mod:`emulator.bus.several`).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, NamedTuple

from drive.errors import ConfigError
from drive.settings.controller import DriveSettings, load_settings
from drive.settings.loader import merged
from drive.settings.yamlfile import load_yaml

# what one loop has once, whatever the number of buses
SHARED_ONLY = (
    "rate_hz",
    "clock",
    "duration_s",
    "feedback_timeout_ticks",
    "feedback_wait_s",
    "enable_timeout_s",
    "listen_s",
    "clear_faults",
    "max_speed",
    "e2e",
    "log",
    "realtime",
)


class BusPlan(NamedTuple):
    """One bus of a run: its name (how messages and the log's channel name it) and its settings."""

    name: str
    settings: DriveSettings


def several_buses(path: str | Path | None, overrides: dict[str, Any]) -> list[BusPlan] | None:
    """Each bus's settings where the file has ``buses:`` (else None: one bus, the file's
    own); raises :class:`ConfigError` naming the file, the entry and the key."""
    if path is None:
        return None
    data = load_yaml(path)
    return buses_of(data, str(path), overrides) if "buses" in data else None


def buses_of(data: dict[str, Any], path: str, overrides: dict[str, Any] | None = None) -> list[BusPlan]:
    """Each bus's settings of the mapping ``data`` (a file's, named ``path`` in errors)."""
    overrides = overrides or {}
    entries = data.get("buses")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: buses: expected a list of buses' settings, got {entries!r}")
    if any(k in overrides for k in ("bus", "buses")):
        raise ConfigError(f"{path}: buses: each names its own bus; -i/-c/-b are for one")
    shared = {k: v for k, v in data.items() if k != "buses"}
    plans: list[BusPlan] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(entries):
        where = f"{path}: buses[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping of a bus's settings, got {entry!r}")
        once = [k for k in entry if k in SHARED_ONLY]
        if once:
            raise ConfigError(f"{where}: {once[0]}: one loop ticks every bus: set it at the top of the file")
        name = str(entry.get("name", f"bus{i}"))
        mapping = merged(merged(shared, {k: v for k, v in entry.items() if k != "name"}), overrides)
        settings = load_settings(None, mapping, overrides_where=where)
        which = f"{settings.bus.get('interface')} {settings.bus.get('channel')}"
        for key, said in ((which, f"names the bus {which}"), (f"name {name}", f"is named {name!r}")):
            if key in seen:
                raise ConfigError(f"{where}: {said}, as buses[{seen[key]}] is: one bus, one entry")
            seen[key] = i
        plans.append(BusPlan(name, settings))
    return _one_clock(plans)


def _one_clock(plans: list[BusPlan]) -> list[BusPlan]:
    """One loop, one clock: local where a bus's drives need one (MIT mode, moteus reply to
    each frame), else the drives' own; each bus's settings say it."""
    local = any(p.settings.clock == "local" for p in plans)
    return [BusPlan(p.name, replace(p.settings, clock="local" if local else "drive")) for p in plans]


def recorded(plans: list[BusPlan]) -> dict[str, Any]:
    """The settings of a run on several buses as its run record keeps them: the keys the
    buses share, and each bus's others in its entry (read back by :func:`buses_of`)."""
    first = asdict(plans[0].settings)
    shared = {k: v for k, v in first.items() if k in SHARED_ONLY}
    entries = [
        {"name": p.name, **{k: v for k, v in asdict(p.settings).items() if k not in SHARED_ONLY}}
        for p in plans
    ]
    return {**shared, "buses": entries}


def bus_named(plans: list[BusPlan], axis: str | None) -> int | None:
    """The place of the bus an axis's name says (``left.node1``, or ``left`` alone; no name:
    the first bus); None where the run has no bus of that name."""
    names = [p.name for p in plans]
    bus = names[0] if axis is None else axis.split(".", 1)[0]
    return names.index(bus) if bus in names else None


def axis_name(settings: DriveSettings, node_id: int, bus: str = "") -> str:
    """How the summary, the log's reader and the messages name the axis at ``node_id``: by
    its bus where the run has several (``left.node1``), else as ``settings`` name it."""
    return f"{bus}.node{node_id}" if bus else settings.axis_name(node_id)
