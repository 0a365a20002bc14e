"""Opening the CAN bus: python-can's configuration, checked, and one line when it fails.

Both programs open their bus here.  The configuration follows python-can (``can.Bus``
keyword arguments, ``can.ini`` / ``~/.canrc`` sections, ``CAN_INTERFACE`` and
``CAN_CHANNEL``); what is added:

- SocketCAN: the channel must exist and be up, and a bitrate given must be the one the
  interface runs at (``ip -details``), each said in one line before anything is sent;
  kernel receive filters on the ids the loop reads and the ids it sends (which it
  watches), and no echo of its own frames, unless the settings say otherwise;
- socketcand: ``channel: socketcand://HOST:PORT/NAME`` stands for ``host``, ``port`` and
  ``channel: NAME`` (the emulator prints its server that way), the socket is tuned for
  latency, a port nobody listens on or a full server is said at once instead of
  python-can's 10 s of retries, and a session the server ends is said as such
  (:mod:`drive.base.socketcand`), not taken for a silent bus.
"""

from __future__ import annotations

import json
import logging
import shutil
import socket
import subprocess
from collections.abc import Iterable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import can

from drive.base.canid import EXTENDED
from drive.errors import BusError, ConfigError

# buses to real drives (python-can interface names), as opposed to the emulator's
HARDWARE = (
    "socketcan",
    "pcan",
    "kvaser",
    "vector",
    "ixxat",
    "nican",
    "slcan",
    "gs_usb",
    "canalystii",
    "seeedstudio",
)
SOCKETCAND_PORT = 29536
# buses nothing but the emulator can be on: python-can's in-process ones
EMULATED = ("emulator", "virtual")


def is_emulated(bus: str | can.BusABC | None) -> bool:
    """Whether ``bus`` (an interface name, or an open bus) can only carry the emulator's
    drives: the in-process emulator bus (it says so) or python-can's ``virtual``."""
    if isinstance(bus, can.BusABC):
        from can.interfaces.virtual import VirtualBus

        return bool(getattr(bus, "emulated", False)) or isinstance(bus, VirtualBus)
    return bus in EMULATED


def is_lockstep(bus: str | can.BusABC | None) -> bool:
    """Whether ``bus`` (an interface name, or an open bus) carries drives that advance a
    sample per command, at the programs' pace (the in-process emulator bus says so)."""
    if isinstance(bus, can.BusABC):
        return bool(getattr(bus, "lockstep", False))
    return bus == "emulator"


def shut(bus: can.BusABC) -> None:
    """Shut ``bus`` down; one that already died cannot close cleanly, and python-can is kept
    from trying again at exit."""
    try:
        bus.shutdown()
    except Exception:  # nothing is left to do
        bus._is_shutdown = True


IFF_UP = 0x1
SYS_NET = Path("/sys/class/net")  # where Linux lists network interfaces, CAN ones too


def socketcan_config(config: dict[str, Any], axes: Iterable[Any], watched: Iterable[int]) -> dict[str, Any]:
    """On SocketCAN, kernel receive filters on the ids the profiles read and on the ids
    ``watched`` (the loop's own: a frame there is another sender's), and no echo of the
    loop's own frames, unless the settings say otherwise; other buses as given."""
    if config.get("interface") != "socketcan":
        return config
    ids = sorted({i for axis in axes for i in axis.profile.receive_ids()} | set(watched))
    filters = [
        {"can_id": i & 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}
        if i & EXTENDED
        else {"can_id": i, "can_mask": 0x7FF, "extended": False}
        for i in ids
    ]
    return {"can_filters": filters, "receive_own_messages": False, **config}


def socketcand_config(config: dict[str, Any]) -> dict[str, Any]:
    """``channel: socketcand://HOST:PORT/NAME`` as python-can's ``host``, ``port`` and
    ``channel``; latency tuning on unless set."""
    channel = str(config.get("channel", ""))
    out = {"tcp_tune": True, **config}
    if channel.startswith("socketcand://"):
        url = urlsplit(channel)
        name = url.path.strip("/")
        try:
            port = url.port or SOCKETCAND_PORT
        except ValueError:
            raise ConfigError(f"bus channel {channel}: the port is not a number from 0 to 65535") from None
        if not url.hostname or not name:
            raise ConfigError(f"bus channel {channel}: expected socketcand://HOST:PORT/CHANNEL")
        out.update(host=url.hostname, port=port, channel=name)
    return out


def _named(config: dict[str, Any]) -> str:
    """The bus by what names it, not the filters and options added for it."""
    return ", ".join(
        f"{k} {config[k]}" for k in ("interface", "channel", "bitrate", "context") if k in config
    )


def _check_socketcan(config: dict[str, Any]) -> None:
    channel = config.get("channel")
    if not channel:
        return  # python-can reads it from its own configuration
    where = f"CAN bus ({_named(config)})"
    net = SYS_NET / str(channel)
    if not net.exists():
        raise ConfigError(
            f"{where}: no network interface {channel} (a virtual one: modprobe vcan; "
            f"ip link add dev {channel} type vcan; ip link set up {channel})"
        )
    try:
        flags = int((net / "flags").read_text(), 16)
    except (OSError, ValueError):
        flags = IFF_UP
    if not flags & IFF_UP:
        raise ConfigError(f"{where}: {channel} is down (ip link set {channel} up type can bitrate ...)")
    wanted = config.get("bitrate")
    ip = shutil.which("ip")
    if wanted is None or ip is None:
        return
    try:
        shown = subprocess.run(
            [ip, "-details", "-json", "link", "show", "dev", str(channel)],
            capture_output=True,
            text=True,
            timeout=5,
        )
        info = json.loads(shown.stdout)[0]["linkinfo"]["info_data"]
        actual = info["bittiming"]["bitrate"]
    except (OSError, subprocess.SubprocessError, ValueError, LookupError, TypeError):
        return  # vcan has no bit timing; an adapter that does not say cannot be checked
    if int(actual) != int(wanted):
        raise ConfigError(
            f"{where}: {channel} runs at {int(actual)} bit/s, not the {int(wanted)} asked for "
            f"(ip link set {channel} down; ip link set {channel} up type can bitrate {int(wanted)})"
        )


GREETING_S = 2.0  # how long a socketcand server may take to say hello


def _check_socketcand(config: dict[str, Any]) -> None:
    host, port = config.get("host"), config.get("port")
    if host is None or port is None:
        raise ConfigError(
            f"CAN bus ({_named(config)}): socketcand needs host and port "
            "(channel socketcand://HOST:PORT/NAME, or --bus-kwargs host=... port=...)"
        )
    try:
        with socket.create_connection((str(host), int(port)), timeout=GREETING_S) as probe:
            greeting = probe.recv(64)  # python-can's client would wait for it without a bound
    except TimeoutError:
        raise ConfigError(
            f"CAN bus ({_named(config)}): {host}:{port} took the connection and said nothing "
            f"for {GREETING_S:g} s: not a socketcand server (expected '< hi >')"
        ) from None
    except OSError as exc:
        raise ConfigError(
            f"CAN bus ({_named(config)}): nothing answers on {host}:{port} ({exc.strerror or exc})"
        ) from None
    if greeting.startswith(b"< error ") and greeting.rstrip().endswith(b">"):
        said = greeting.decode("ascii", "replace").strip()[8:-1].strip()
        raise ConfigError(
            f"CAN bus ({_named(config)}): the socketcand server on {host}:{port} refused the "
            f"connection: {said}"
        )
    if not greeting.startswith(b"< hi >"):
        raise ConfigError(
            f"CAN bus ({_named(config)}): {host}:{port} greeted with {greeting[:32]!r}: not a "
            "socketcand server (expected '< hi >')"
        )


# python-can interfaces that another package provides (python-can finds them by entry point)
PLUGIN_INTERFACES = {"remote": "python-can-remote"}


def missing_plugin(interface: object) -> str | None:
    """What to install for ``interface`` where another package provides it and that package is
    not installed; None otherwise."""
    package = PLUGIN_INTERFACES.get(str(interface))
    if package is None or interface in can.interfaces.VALID_INTERFACES:
        return None
    return f"interface {interface!r} is {package}'s, which is not installed: pip install {package}"


def open_bus(config: dict[str, Any]) -> can.BusABC:
    """``can.Bus(**config)`` with python-can's configuration sources, or one clear line."""
    context = config.get("context")
    sources = (
        config,
        can.util.load_environment_config(context),
        can.util.load_file_config(section=context or "default"),
    )
    if not any(source.get("interface") for source in sources):
        raise ConfigError(
            "no CAN bus configured: give one with -i INTERFACE -c CHANNEL, a bus: mapping in the "
            "settings file, or python-can's can.ini / CAN_INTERFACE"
        )
    interface = config.get("interface")
    if interface == "socketcand":
        config = socketcand_config(config)
        _check_socketcand(config)
        # python-can's client warns of every message split across two reads, which TCP may do,
        # and logs a traceback for a line it cannot parse, which SocketcandBus names instead
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.CRITICAL)
    elif interface == "socketcan":
        _check_socketcan(config)
    try:
        if interface == "socketcand":
            from drive.base.socketcand import SocketcandBus

            given = {k: v for k, v in config.items() if k != "context"}
            settings = can.util.load_config(config=given, context=config.get("context"))
            settings.pop("interface")
            return SocketcandBus(**settings)
        return can.Bus(**config)
    except can.CanInterfaceNotImplementedError as exc:
        raise ConfigError(f"CAN bus ({_named(config)}): {missing_plugin(interface) or exc}") from None
    except (can.CanError, ValueError, TypeError) as exc:  # what the backend or the server refuses
        raise ConfigError(f"cannot open the CAN bus ({_named(config)}): {exc}") from None
    except Exception as exc:  # python-can raises many types for a bus that cannot open
        raise BusError(f"cannot open the CAN bus ({_named(config)}): {exc}") from None
