"""Loading a DBC file, with errors that name the file; the DBC files the package ships.

The top-level ``dbc/`` folder is the one source of the built-in DBC files; the package
maps it in as ``drive.dbc`` (``pyproject.toml``), so a wheel carries them and an
editable install reads them in place.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cantools

from drive.errors import ConfigError
from drive.files import read_capped

MAX_DBC_BYTES = 8 << 20  # the largest vehicle DBCs are a few MB


def load_can_database(path: str | Path) -> cantools.database.can.Database:
    """``path`` loaded by cantools in strict mode, or a ConfigError naming the file."""
    raw = read_capped(path, "a DBC file", MAX_DBC_BYTES)
    try:
        db = cantools.database.load_string(raw.decode("utf-8", "replace"), "dbc", strict=True)
    except Exception as exc:  # cantools raises several parser error types
        # the parser quotes the file's bytes: printed escaped and short, never raw
        said = str(exc).encode("unicode_escape").decode("ascii") or f"{type(exc).__name__}, no reason given"
        raise ConfigError(f"{path}: not a valid DBC file: {said[:120]}") from None
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(f"{path}: not a CAN database")
    return db


def builtin_dbc(name: str) -> Path:
    """The path of the shipped DBC file ``name`` (``drive.dbc``, ``odrive_cansimple.dbc``...)."""
    try:
        return Path(str(resources.files("drive.dbc").joinpath(name)))
    except ModuleNotFoundError:  # a source checkout or an editable install: dbc/ beside drive/
        return Path(__file__).resolve().parents[2] / "dbc" / name
