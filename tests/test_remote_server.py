"""The emulator's server over python-can-remote's WebSocket protocol (``serve.protocol:
remote``), which carries CAN FD: python-can-remote's own client on one side, hostile ones
on the other.  Real sockets on 127.0.0.1; every wait is for an event, bounded."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
from collections.abc import Iterator

import can
import pytest

from emulator.bus.hub import Hub
from emulator.bus.remote import RemoteClient
from emulator.bus.server import SocketcandServer
from tests.test_server import Recorder, read_until_closed, until

pytest.importorskip("can_remote")

KEY = base64.b64encode(b"0123456789abcdef").decode()
UPGRADE = (
    "GET /emulator HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
    f"Sec-WebSocket-Key: {KEY}\r\nSec-WebSocket-Version: 13\r\n"
    "Sec-WebSocket-Protocol: can.binary+json.v1, can.json.v1\r\n\r\n"
).encode()


def ws(opcode: int, payload: bytes, masked: bool = True, fin: bool = True) -> bytes:
    """A client's WebSocket frame."""
    n = len(payload)
    head = bytes([(0x80 if fin else 0) | opcode])
    mark = 0x80 if masked else 0
    if n <= 125:
        head += bytes([mark | n])
    else:
        head += bytes([mark | 126]) + struct.pack(">H", n)
    if not masked:
        return head + payload
    mask = os.urandom(4)
    return head + mask + bytes(b ^ mask[i & 3] for i, b in enumerate(payload))


REQUEST = ws(1, json.dumps({"type": "bus_request", "payload": {"config": {}}}).encode())


def binary(arb: int, data: bytes, flags: int = 0x8 | 0x10, dlc: int | None = None) -> bytes:
    head = struct.pack(">dIBB", 1.0, arb, len(data) if dlc is None else dlc, flags)
    return ws(2, b"\x01" + head + data)


@pytest.fixture(params=[True, False], ids=["fd", "classic"])
def served(request: pytest.FixtureRequest) -> Iterator[tuple[Hub, SocketcandServer, Recorder]]:
    hub = Hub(data_bitrate=5_000_000 if request.param else None)
    drive = Recorder()
    hub.join(drive)
    server = SocketcandServer(
        hub, "127.0.0.1", 0, max_clients=4, handshake_s=0.5, client_class=RemoteClient
    ).start()
    yield hub, server, drive
    server.close()


def client(server: SocketcandServer) -> can.BusABC:
    return can.Bus(interface="remote", channel=server.url)


def test_python_can_remote_carries_fd_frames_with_their_flags_both_ways(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    hub, server, drive = served
    if not hub.fd:
        pytest.skip("a classic bus: the next test")
    assert server.url.startswith("ws://127.0.0.1:") and server.url.endswith("/emulator")
    a, b = client(server), client(server)
    try:
        assert "CAN FD" in a.channel_info
        sent = can.Message(
            arbitration_id=0x8001,
            is_extended_id=True,
            is_fd=True,
            bitrate_switch=True,
            error_state_indicator=True,
            data=bytes(range(64)),
        )
        a.send(sent)
        until(lambda: len(drive.frames) == 1, "the frame to reach the drive")
        got = b.recv(5.0)
        for msg in (drive.frames[0], got):
            assert msg is not None and msg.arbitration_id == 0x8001 and msg.is_extended_id
            assert msg.is_fd and msg.bitrate_switch and msg.error_state_indicator
            assert bytes(msg.data) == bytes(range(64))
        # the drive's FD answer, 11-bit, reaches both clients stamped by the bus
        answer = can.Message(
            arbitration_id=0x100,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=b"\x50" * 12,
            timestamp=3.5,
        )
        hub.send(answer, drive)
        for bus in (a, b):
            msg = bus.recv(5.0)
            assert msg is not None and msg.arbitration_id == 0x100 and not msg.is_extended_id
            assert msg.is_fd and msg.bitrate_switch and not msg.error_state_indicator
            assert bytes(msg.data) == b"\x50" * 12 and msg.timestamp == 3.5
        assert a.recv(0.2) is None  # its own frame never came back
        assert sum(s["frames"] for s in hub.report()["senders"].values()) == 2
    finally:
        a.shutdown()
        b.shutdown()
    until(lambda: not server.clients, "both clients to be reaped")
    assert server.counts["reaped"] == 2 and server.counts["violations"] == 0


def test_a_classic_bus_takes_classic_frames_and_refuses_fd_ones(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    hub, server, drive = served
    if hub.fd:
        pytest.skip("an FD bus: the test before")
    a = client(server)
    try:
        assert "classic CAN" in a.channel_info
        a.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b"\x01\x02"))
        until(lambda: len(drive.frames) == 1, "the classic frame to reach the drive")
        assert not drive.frames[0].is_fd
        a.send(can.Message(arbitration_id=0x101, is_extended_id=False, is_fd=True, data=bytes(12)))
        until(lambda: server.counts["violations"] == 1, "the FD frame to be refused")
        assert [r for r in server.reasons if "CAN FD frame (0x101) on the emulator's classic bus" in r]
    finally:
        try:
            a.shutdown()
        except OSError:  # python-can-remote's close of a session the server ended: it is closed
            a._is_shutdown = True
    assert len(drive.frames) == 1


HOSTILE = [
    (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", b"", "expected Upgrade: websocket"),
    (UPGRADE.replace(b"Version: 13", b"Version: 8"), b"", "expected Sec-WebSocket-Version: 13"),
    (UPGRADE.replace(b"can.binary+json.v1, ", b""), b"", "expected the subprotocol can.binary+json.v1"),
    (UPGRADE.replace(b"/emulator", b"/vcan0"), b"", "could not open bus 'vcan0'"),
    (b"POST / HTTP/1.1\r\n\r\n", b"", "expected a WebSocket upgrade"),
    (b"GET / HTTP/1.1\r\n" + b"X: y\r\n" * 700, b"", "longer than 4096 bytes"),
    (UPGRADE, ws(2, b"\x01" + bytes(14)), "a WebSocket message of opcode 2 where a text event was due"),
    (UPGRADE, ws(1, b"{not json"), "not JSON"),
    (UPGRADE, ws(1, b'{"type": "periodic_start"}'), "expected a bus_request first"),
    (UPGRADE, REQUEST + ws(2, b"\x01" + bytes(14), masked=False), "an unmasked WebSocket frame"),
    (UPGRADE, REQUEST + ws(2, b"\x01" + bytes(14), fin=False), "a fragmented WebSocket message"),
    (UPGRADE, REQUEST + ws(2, b"\x01" + bytes(5000)), "a WebSocket message of 5001 bytes (at most 4096)"),
    (UPGRADE, REQUEST + ws(2, b"\x07"), "not a CAN frame"),
    (UPGRADE, REQUEST + binary(0x101, bytes(13)), "13 data bytes is no CAN FD frame's length"),
    (UPGRADE, REQUEST + binary(0x101, bytes(12), flags=0), "12 data bytes is no classic frame's length"),
    (UPGRADE, REQUEST + binary(0x101, bytes(8), dlc=9), "DLC 9 with 8 data bytes"),
    (UPGRADE, REQUEST + binary(0x801, bytes(8), flags=0x8), "id 801 out of range"),
    (UPGRADE, REQUEST + binary(0x101, bytes(8), flags=0x2), "a remote or error frame"),
    (UPGRADE, REQUEST + ws(1, b'{"type": "periodic_start", "payload": {}}'), "not served here"),
    (
        UPGRADE,
        REQUEST + ws(1, b'{"type": "message", "payload": {"arbitration_id": 1, "channel": "x"}}'),
        "keys",
    ),
]


@pytest.mark.parametrize(("upgrade", "then", "why"), HOSTILE)
def test_what_is_not_the_protocol_closes_the_client_and_is_never_passed_on(
    served: tuple[Hub, SocketcandServer, Recorder], upgrade: bytes, then: bytes, why: str
) -> None:
    _, server, drive = served
    listener = client(server)
    try:
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        sock.sendall(upgrade + then)
        said = read_until_closed(sock)
        sock.close()
        assert why.encode() in said, said
        assert listener.recv(0.2) is None
    finally:
        listener.shutdown()
    assert drive.frames == []
    assert server.counts["violations"] == 1


def test_one_client_more_than_the_cap_is_told_so_in_http(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    _, server, _ = served
    held = []
    for _ in range(server.max_clients):
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        sock.sendall(UPGRADE + REQUEST)
        held.append(sock)
    try:
        until(lambda: len(server.clients) == server.max_clients, "the held clients to join")
        extra = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        said = read_until_closed(extra)
        extra.close()
        assert said.startswith(b"HTTP/1.1 503") and b"server full (4 of 4 clients)" in said
        assert server.counts["refused"] == 1
    finally:
        for sock in held:
            sock.close()
    until(lambda: not server.clients, "the held clients to be reaped")


def test_an_fd_frame_holds_the_wire_at_the_nominal_rate_then_the_data_rate() -> None:
    from tests.iso11898 import classic_bits, fd_bits

    now = [0]
    hub = Hub(1_000_000, clock=lambda: now[0], data_bitrate=5_000_000)
    drive = Recorder()
    hub.join(drive)
    nominal, data = fd_bits(64, True)
    for brs, took in ((True, nominal * 1000 + data * 200), (False, (nominal + data) * 1000)):
        start = hub.free_at
        now[0] = start
        msg = can.Message(
            arbitration_id=0x8001, is_extended_id=True, is_fd=True, bitrate_switch=brs, data=bytes(64)
        )
        assert hub.send(msg, "client")
        assert hub.free_at - start == took  # ns at 1 Mbit/s nominal, 5 Mbit/s data
    now[0] = hub.free_at
    assert hub.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=bytes(8)), "client")
    assert (
        hub.free_at - now[0] == classic_bits(8)[1] * 1000
    )  # a classic frame: its worst case at the nominal rate
    assert len(drive.frames) == 3
