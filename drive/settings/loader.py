"""Settings from a file, with what the command line sets on top: each error names its source.

The file is checked on its own first, so that a bad value in it is said with the file's
name; then the command line's keys (``--duration``, ``--set KEY=VALUE``...) are laid over
it and checked again, a bad value said as the command line's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from drive.errors import ConfigError
from drive.settings.schema import from_mapping
from drive.settings.yamlfile import load_yaml

T = TypeVar("T")
COMMAND_LINE = "the command line"


def merged(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``top`` laid over it, mapping into mapping (a key of ``top`` that holds
    a mapping sets the keys it names, not the whole mapping)."""
    out = dict(base)
    for key, value in top.items():
        below = out.get(key)
        out[key] = merged(below, value) if isinstance(value, dict) and isinstance(below, dict) else value
    return out


def inherited(data: dict[str, Any], keys: tuple[str, ...], whole: tuple[str, ...] = ()) -> dict[str, Any]:
    """``data`` with each entry of its ``axes`` given what the top level sets of ``keys``
    (a mapping merged under the entry's own, :func:`merged`; a value where the entry sets
    none) and of ``whole`` (where the entry sets none: a reference is one whole, its params
    those of its type).  A top-level key then means every axis, as it means the one axis of
    a file without ``axes``; an entry that is not a mapping is left for the check to name."""
    axes = data.get("axes")
    shared = {k: data[k] for k in (*keys, *whole) if k in data}
    if not isinstance(axes, list) or not shared:
        return data
    out = []
    for entry in axes:
        if isinstance(entry, dict):
            entry = dict(entry)
            for key, value in shared.items():
                own = entry.get(key)
                if key in keys and isinstance(value, dict) and isinstance(own, dict):
                    entry[key] = merged(value, own)
                elif key not in entry:
                    entry[key] = value
        out.append(entry)
    return {**data, "axes": out}


def dotted(key: str, value: Any) -> dict[str, Any]:
    """``a.b.c`` = ``value`` as the nested mapping ``{"a": {"b": {"c": value}}}``."""
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"{COMMAND_LINE}: --set {key}: expected KEY or KEY.SUBKEY...=VALUE")
    out: dict[str, Any] = {parts[-1]: value}
    for part in reversed(parts[:-1]):
        out = {part: out}
    return out


def load(
    cls: type[T],
    path: str | Path | None,
    overrides: dict[str, Any] | None = None,
    where: str | None = None,
    overrides_where: str = COMMAND_LINE,
    data: dict[str, Any] | None = None,
) -> T:
    """``cls`` from the YAML file ``path`` (defaults where absent or ``None``), then with
    ``overrides`` laid over it (:func:`merged`); ``where``, ``overrides_where``: how errors
    name the file's values (default: the file, else "defaults") and the overrides';
    ``data``: the file's mapping, where the caller has read it already."""
    if data is None:
        data = load_yaml(path) if path is not None else {}
    where = where or (str(path) if path is not None else "defaults")
    # what each of several axes takes from the top level (DriveSettings, EmulatorSettings)
    keys, whole = getattr(cls, "AXES_INHERIT", ((), ()))
    settings = from_mapping(cls, inherited(data, keys, whole), where)
    if not overrides:
        return settings
    return from_mapping(cls, inherited(merged(data, overrides), keys, whole), overrides_where)
