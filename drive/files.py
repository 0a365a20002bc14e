"""Reading the files a user names (settings, DBC, EDS, logs): regular files only, capped.

A FIFO, a device or a socket given as a settings file would hang the program or read
forever (``/dev/zero``); a file is opened without blocking, refused unless it is a
regular file, and read only up to a cap, so each of those is one line, at once.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from drive.errors import ConfigError

KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a folder",
}


def read_capped(path: str | Path, what: str, max_bytes: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes``; else a ConfigError
    naming the file and ``what`` it should have been."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file ({what})") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror} ({what})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = KINDS.get(stat.S_IFMT(mode), "not a regular file")
            raise ConfigError(f"{p}: {kind}, not a file ({what})")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror} ({what})") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ConfigError(f"{p}: more than {max_bytes} bytes; {what} is at most that")
    return data


def check_regular(path: str | Path, what: str) -> Path:
    """``path`` if it is a regular file (one a reader may open without hanging); else a
    ConfigError naming the file and ``what`` it should have been."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file ({what})") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror} ({what})") from None
    if not stat.S_ISREG(mode):
        kind = KINDS.get(stat.S_IFMT(mode), "not a regular file")
        raise ConfigError(f"{p}: {kind}, not a file ({what})")
    return p
