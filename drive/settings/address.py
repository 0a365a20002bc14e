"""A served address as the settings and the command line give it: ``HOST:PORT``."""

from __future__ import annotations

from drive.errors import ConfigError

FOXGLOVE = "127.0.0.1:8765"  # Foxglove's own default port, on loopback only


def parse_address(text: str, key: str = "foxglove") -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``, or ``:PORT``) as (host, port); refused in one line."""
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host, port_text = port_text, "8765"
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"{key}: expected HOST:PORT (127.0.0.1:8765), got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"{key}: expected a port in 0..65535, got {port}")
    return host, port
