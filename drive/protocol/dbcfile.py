"""Loading a DBC file, with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cantools

from drive.errors import ConfigError


def load_can_database(path: str | Path) -> cantools.database.can.Database:
    """``path`` loaded by cantools in strict mode, or a ConfigError naming the file."""
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except FileNotFoundError:
        raise ConfigError(f"{path}: DBC file not found") from None
    except Exception as exc:  # cantools raises several parser error types
        raise ConfigError(f"{path}: not a valid DBC file: {exc}") from None
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(f"{path}: not a CAN database")
    return db
