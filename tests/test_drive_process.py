"""The served bus's drives in a process of their own (``serve.drive_process``), and the
server's turn, which reads the senders with nothing waiting for the wire first."""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from emulator.bus.hub import Hub
from emulator.bus.link import LinkBus, Records, attach, pack, unpack
from emulator.bus.server import Client, Handshake, SocketcandServer


@given(
    arb=st.integers(0, 0x1FFFFFFF),
    extended=st.booleans(),
    fd=st.booleans(),
    brs=st.booleans(),
    data=st.binary(max_size=64),
    stamp=st.floats(0, 2e9, allow_nan=False),
)
def test_a_frame_crosses_the_link_whole(
    arb: int, extended: bool, fd: bool, brs: bool, data: bytes, stamp: float
) -> None:
    arb = arb if extended else arb & 0x7FF
    data = data if fd else data[:8]
    msg = can.Message(
        arbitration_id=arb,
        is_extended_id=extended,
        is_fd=fd,
        bitrate_switch=fd and brs,
        data=data,
        timestamp=stamp,
    )
    got = unpack(pack(msg))
    assert got.equals(msg, timestamp_delta=0.0) and got.is_fd == fd


def test_records_fed_in_pieces_come_out_whole_and_in_order() -> None:
    frames = [can.Message(arbitration_id=i, data=bytes([i] * (i % 9)), timestamp=i) for i in range(20)]
    stream = b"".join(pack(m) for m in frames)
    records = Records()
    for start in range(0, len(stream), 37):  # cut across records
        records.feed(stream[start : start + 37])
    assert [(m.arbitration_id, bytes(m.data)) for m in records.frames] == [
        (m.arbitration_id, bytes(m.data)) for m in frames
    ]


def raw_client(server: SocketcandServer, name: str) -> tuple[Client, socket.socket]:
    """A client already in raw mode on the bus, and the socket its peer writes to."""
    ours, theirs = socket.socketpair()
    ours.setblocking(False)
    c = Client(server, ours, name)
    c.take(b"< open emulator >< rawmode >")  # its handshake, as a client's own bytes
    assert c.state is Handshake.RAW
    server.clients[c.fileno] = c
    server.selector.register(ours, 1, c)  # EVENT_READ
    return c, theirs


def test_a_turn_reads_the_sender_with_nothing_waiting_before_the_floods() -> None:
    """Fifteen flooders' sockets full and the controller's one frame ready at once: the
    controller's frame is queued for the wire before any flood frame of that turn (before,
    a turn read in the selector's order, the flooders' first, and the controller's frame
    waited for all their parsing: 10 to 45 ms under load)."""
    order = itertools.count(1)
    hub = Hub(clock=order.__next__)  # each frame's queueing time is its place in line
    server = SocketcandServer(hub, "127.0.0.1", 0)
    try:
        assert hub.send(can.Message(arbitration_id=0x7FF, data=b"\0" * 8), "someone")  # the wire busy
        flood = [raw_client(server, f"flood {i}") for i in range(15)]
        for c, peer in flood:
            assert hub.send(can.Message(arbitration_id=0x7FF, data=b"\0" * 8), c)  # already behind
            peer.sendall(b"< send 7FF 8 1 2 3 4 5 6 7 8 >" * 100)
        _, peer = raw_client(server, "controller")
        peer.sendall(b"< send 101 2 0 1 >")
        server._turn(server.selector.select(timeout=1.0))
        heads = {s.name: s.queue for s in hub._senders.values()}
        queued = heads["controller"][0][0]
        later_floods = [t for name, q in heads.items() if name != "controller" for t, _ in list(q)[1:]]
        assert later_floods and queued < min(later_floods)
    finally:
        server.close()


def served_emulator(tmp_path: Path, **serve: object) -> subprocess.Popen[str]:
    config = tmp_path / "emulator.yaml"
    config.write_text(
        yaml.safe_dump({"serve": {"host": "127.0.0.1", "port": 0, **serve}, "mode": "realtime"})
    )
    return subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--config", str(config), "--exit-with-parent"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(p) for p in f.read().split()]


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="reads /proc")
def test_the_drive_runs_apart_answers_through_the_server_and_ends_with_its_parent(tmp_path: Path) -> None:
    """The real-time drive is a process of its own: it answers a client through the served
    bus, and it ends when the emulator dies, even by SIGKILL (its standard input closes)."""
    emu = served_emulator(tmp_path)
    assert emu.stdout is not None
    try:
        url = emu.stdout.readline().split()[-1]  # "emulator: serving URL"
        (drive,) = children(emu.pid)
        host, port = url.split("//")[1].split("/")[0].rsplit(":", 1)
        with can.Bus(interface="socketcand", channel="emulator", host=host, port=int(port)) as bus:
            got = bus.recv(5.0)  # the drive's status, which it sends every few samples
            assert got is not None and not got.is_error_frame
    finally:
        emu.kill()
        emu.wait()
    pause = threading.Event()
    for _ in range(200):
        if not alive(drive):
            break
        pause.wait(0.025)
    else:
        raise AssertionError("the drives' process outlived the emulator's SIGKILL")


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has ended: its parent, gone, never reaps it
    except FileNotFoundError:
        return False


def test_a_link_that_closes_stops_the_drive_side() -> None:
    hub = Hub()
    server = SocketcandServer(hub, "127.0.0.1", 0)
    closed = threading.Event()
    end = attach(server, "drive 1")
    bus = LinkBus(end, "drive 1", closed)
    server.start()
    try:
        bus.send(can.Message(arbitration_id=0x123, data=b"\1"))
        server.close()  # the server's end goes
        assert bus.recv(5.0) is None and closed.is_set()
    finally:
        bus.shutdown()
