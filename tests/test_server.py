"""The emulator's socketcand server: python-can's own client on one side, hostile ones on
the other.  Real sockets on 127.0.0.1; every wait is for an event (a frame, a closed
socket, a count), bounded so that a broken server fails the test instead of hanging it."""

from __future__ import annotations

import re
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator

import can
import pytest
from can.interfaces.socketcand.socketcand import (
    convert_ascii_message_to_can_message,
    convert_can_message_to_ascii_message,
)
from hypothesis import given
from hypothesis import strategies as st

from drive.protocol.busload import frame_bits
from emulator.bus.hub import Hub
from emulator.bus.server import SocketcandServer, Violation, format_frame, parse_send


class Recorder:
    """A member of the hub that keeps what it is given (the drive's place, in these tests)."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def deliver(self, msg: can.Message) -> None:
        self.frames.append(msg)


def until(condition: Callable[[], bool], what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


@pytest.fixture
def served() -> Iterator[tuple[Hub, SocketcandServer, Recorder]]:
    hub = Hub()
    drive = Recorder()
    hub.join(drive)
    server = SocketcandServer(hub, "127.0.0.1", 0, max_clients=4, handshake_s=0.5).start()
    yield hub, server, drive
    server.close()


def client(server: SocketcandServer) -> can.BusABC:
    return can.Bus(
        interface="socketcand", channel="emulator", host="127.0.0.1", port=server.port, tcp_tune=True
    )


def raw(server: SocketcandServer, *say: bytes) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    assert sock.recv(64) == b"< hi >"
    for text in say:
        sock.sendall(text)
    return sock


def read_until_closed(sock: socket.socket) -> bytes:
    got = b""
    while chunk := sock.recv(4096):
        got += chunk
    return got


def test_python_cans_client_joins_the_bus_and_never_hears_itself(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    hub, server, drive = served
    a, b = client(server), client(server)
    try:
        sent = can.Message(arbitration_id=0x101, data=bytes(range(8)), is_extended_id=False)
        a.send(sent)
        got = b.recv(5.0)
        assert got is not None and got.arbitration_id == 0x101 and bytes(got.data) == bytes(range(8))
        until(lambda: len(drive.frames) == 1, "the drive to get the frame")
        assert drive.frames[0].arbitration_id == 0x101 and bytes(drive.frames[0].data) == bytes(range(8))
        # the drive's answer reaches both clients, stamped by the bus
        answer = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02", timestamp=12.5)
        hub.send(answer, drive)
        for bus in (a, b):
            msg = bus.recv(5.0)
            assert msg is not None and msg.arbitration_id == 0x1ABCDE and msg.is_extended_id
            assert bytes(msg.data) == b"\x01\x02" and msg.timestamp == 12.5
        assert a.recv(0.2) is None  # its own frame never came back
    finally:
        a.shutdown()
        b.shutdown()
    until(lambda: not server.clients, "both clients to be reaped")
    assert server.counts["reaped"] == 2


@pytest.mark.parametrize(
    "hostile, why",
    [
        (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", "bytes outside a message"),
        (b"< open emulator >< rawmode >< send 101 9 1 2 3 4 5 6 7 8 9 >", "DLC '9' is not one digit 0 to 8"),
        (b"< open emulator >< rawmode >< send 801 1 0 >", "id 801 out of range"),
        (b"< open emulator >< rawmode >< send 101 2 1 >", "DLC 2 with 1 data bytes"),
        (b"< open emulator >< rawmode >< send 101 1 100 >", "data byte '100' is not one or two hex digits"),
        (b"< open emulator >< rawmode >< send 1g1 1 0 >", "id '1g1' is not 3 hex digits"),
        # what Python's int() would take, socketcand does not
        (b"< open emulator >< rawmode >< send 0x101 1 0 >", "id '0x101' is not 3 hex digits"),
        (b"< open emulator >< rawmode >< send 0101 1 0 >", "id '0101' is not 3 hex digits"),
        (b"< open emulator >< rawmode >< send 1_0 2 1 2 >", "id '1_0' is not 3 hex digits"),
        (b"< open emulator >< rawmode >< send 101 +1 0 >", "DLC '+1' is not one digit"),
        (b"< open emulator >< rawmode >< send 101 2 +1 0x2 >", "data byte '+1' is not one or two"),
        (b"< open emulator >< rawmode >< send 101 1 1_ >", "data byte '1_' is not one or two"),
        (b"< open emulator >< rawmode >< send 101 1 <0 >", "data byte '(0' is not"),
        (b"< open emulator >< rawmode >< " + b"x" * 200, "longer than 128 bytes"),
        (b"< open emulator >< rawmode >< \xff\xfe >", "not ASCII"),
        (b"< open emulator >< bcmmode >< add 1 0 101 0 >", "not served here"),
        (b"< rawmode >", "expected 'open CHANNEL' first"),
        (b"< open vcan0 >", "could not open bus 'vcan0'"),
    ],
)
def test_what_is_not_the_protocol_closes_the_client_and_is_never_passed_on(
    served: tuple[Hub, SocketcandServer, Recorder], hostile: bytes, why: str
) -> None:
    _, server, drive = served
    listener = client(server)
    try:
        sock = raw(server, hostile)
        said = read_until_closed(sock)
        sock.close()
        assert why in said.decode("ascii", "replace"), said
        assert re.fullmatch(rb"(\s*<[^<>]*>)*\s*", said), said  # a client may split it on < and >
        assert listener.recv(0.2) is None
    finally:
        listener.shutdown()
    assert drive.frames == []
    assert server.counts["violations"] == 1


def test_one_client_more_than_the_cap_is_refused(served: tuple[Hub, SocketcandServer, Recorder]) -> None:
    _, server, _ = served
    held = [raw(server, b"< open emulator >< rawmode >") for _ in range(server.max_clients)]
    try:
        extra = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        assert read_until_closed(extra) == b"< error server full (4 of 4 clients) >"
        extra.close()
        assert server.counts["refused"] == 1
    finally:
        for sock in held:
            sock.close()
    until(lambda: not server.clients, "the held clients to be reaped")


def test_a_client_that_left_is_not_counted_against_the_next_one() -> None:
    """``drive run`` probes the server's greeting and then opens its session: beside 15
    flooders the probe was still counted when the session came, and the session was told
    "server full (16 of 16 clients)".  The server's thread is stepped by hand here, so the
    probe's close and the session's arrival fall in one of its turns."""
    server = SocketcandServer(Hub(), "127.0.0.1", 0, max_clients=2)
    socks = [socket.create_connection(("127.0.0.1", server.port), timeout=5) for _ in range(2)]
    try:
        server._accept()
        assert len(server.clients) == 2
        socks.pop().close()  # the probe leaves ...
        socks.append(socket.create_connection(("127.0.0.1", server.port), timeout=5))  # ... the session comes
        server._accept()
        server._flush()
        assert socks[-1].recv(64) == b"< hi >"
        assert server.counts["refused"] == 0 and server.counts["reaped"] == 1
        socks.append(socket.create_connection(("127.0.0.1", server.port), timeout=5))
        server._accept()  # two clients that are there: the third is refused
        assert read_until_closed(socks[-1]) == b"< error server full (2 of 2 clients) >"
    finally:
        for sock in socks:
            sock.close()
        server.close()


def test_a_client_that_does_not_finish_its_handshake_is_closed(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    _, server, _ = served
    sock = raw(server, b"< open emulator >")  # and then nothing
    said = read_until_closed(sock)
    sock.close()
    assert said.startswith(b"< ok >< error no handshake within 0.5 s >")


def test_the_servers_wait_for_the_wire_keeps_microseconds(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    """The server's thread waits for the wire to free for the next frame, a frame's bits
    (0.1 ms at 1 Mbit/s).  The default selector, epoll, rounds a timeout up to whole
    milliseconds: every frame queued behind another reached the clients a millisecond late
    (the second of two CiA 402 drives' answers to a SYNC came 1.4 ms after it, and their
    commands missed the 1.6 ms sync window in 5 to 20 % of the periods).  No wait of the
    server's kind of selector for 0.2 ms may take a millisecond every time; epoll's always
    does."""
    _, server, _ = served
    kind = type(server.selector)
    shortest = shortest_wait(kind, 20)
    assert shortest < 0.95e-3, (
        f"{kind.__name__}: the shortest of 20 waits of 0.2 ms took {shortest * 1e3:.2f} ms"
    )
    assert shortest_wait(selectors.EpollSelector, 1) >= 0.95e-3  # the test tells the two apart


def shortest_wait(kind: type[selectors.BaseSelector], tries: int) -> float:
    """The shortest of ``tries`` waits of 0.2 ms on a ``kind`` selector with nothing to read."""
    a, b = socket.socketpair()
    with a, b, kind() as selector:
        selector.register(a, selectors.EVENT_READ)
        waits = []
        for _ in range(tries):
            start = time.perf_counter()
            assert selector.select(0.0002) == []  # nothing to read: the whole timeout
            waits.append(time.perf_counter() - start)
    return min(waits)


def test_a_client_that_does_not_read_is_dropped_and_the_others_get_every_frame(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    hub, server, drive = served
    stuck = raw(server, b"< open emulator >< rawmode >< echo >")
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    reader = client(server)
    reader.send(can.Message(arbitration_id=0x101, is_extended_id=False))  # as a controller does first
    try:
        frames = 10000  # about 400 kB: far beyond what the stuck client's socket and queue hold
        got: list[can.Message] = []

        def read() -> None:
            while len(got) < frames and (msg := reader.recv(5.0)) is not None:
                got.append(msg)

        thread = threading.Thread(target=read)
        thread.start()
        for k in range(frames):
            hub.send(
                can.Message(arbitration_id=0x102, data=struct.pack("<Q", k), is_extended_id=False), drive
            )
            if k % 8 == 0:
                time.sleep(0.001)  # at most a 1 Mbit/s bus's pace, not a loop's
        thread.join(timeout=30)
        assert [struct.unpack("<Q", bytes(m.data))[0] for m in got] == list(range(frames))
        until(lambda: server.counts["dropped_slow"] == 1, "the stuck client to be dropped")
    finally:
        reader.shutdown()
        stuck.close()


def test_a_client_that_resets_is_reaped_and_one_that_floods_is_held_to_the_wire(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    _, server, drive = served
    gone = raw(server, b"< open emulator >< rawmode >")
    gone.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    gone.close()  # RST, as a process killed mid-stream leaves it
    until(lambda: not server.clients, "the reset client to be reaped")
    flood = raw(server, b"< open emulator >< rawmode >")
    flood.settimeout(0.5)
    frame = b"< send 7FF 1 0 >"
    started = time.monotonic()
    try:
        for _ in range(100):
            flood.sendall(frame * 1000)  # 100,000 frames at once: no CAN bus carries that
    except OSError:
        pass  # held back: its socket is not read while its transmit queue is full
    other = raw(server, b"< open emulator >")  # the server still answers another client at once
    assert other.recv(64) == b"< ok >"
    other.close()
    until(lambda: len(drive.frames) > 1000, "the flood to reach the drive")
    passed, elapsed = len(drive.frames), time.monotonic() - started
    wire = 1e6 / (frame_bits(1)[1])  # 1-byte frames a second at 1 Mbit/s
    assert passed <= wire * elapsed + server.hub.tx_queue + 1  # no more than the wire carries
    assert server.counts["violations"] == 0 and len(server.clients) == 1  # held back, not dropped
    flood.close()
    until(lambda: not server.clients, "the flooding client to be reaped")


@given(
    arb=st.integers(0, 0x7FF),
    extended=st.booleans(),
    data=st.binary(max_size=8),
)
def test_frames_cross_with_python_cans_own_conversions(arb: int, extended: bool, data: bytes) -> None:
    if extended:
        arb |= 0x1F000000
    msg = can.Message(arbitration_id=arb, is_extended_id=extended, data=data, timestamp=1234.5)
    said = convert_can_message_to_ascii_message(msg)
    parsed = parse_send(said.strip("<> ").split()[1:])
    assert (parsed.arbitration_id, parsed.is_extended_id, bytes(parsed.data)) == (arb, extended, data)
    back = convert_ascii_message_to_can_message(format_frame(msg).decode())
    assert (back.arbitration_id, back.is_extended_id, bytes(back.data), back.timestamp) == (
        arb,
        extended,
        data,
        1234.5,
    )


def test_parse_send_refuses_an_id_longer_than_29_bits() -> None:
    with pytest.raises(Violation, match="out of range"):
        parse_send(["20000000", "0"])


_TOKEN = st.text(alphabet="0123456789abcdefABCDEFxX_+- ", min_size=1, max_size=9).filter(
    lambda t: t.strip() == t and " " not in t
)


@given(
    arb=st.one_of(_TOKEN, st.from_regex(r"[0-9A-F]{3}|[0-9a-f]{8}", fullmatch=True)),
    dlc=st.one_of(_TOKEN, st.sampled_from("012345678")),
    data=st.lists(st.one_of(_TOKEN, st.from_regex(r"[0-9a-fA-F]{1,2}", fullmatch=True)), max_size=9),
)
def test_parse_send_takes_exactly_what_python_cans_client_could_have_said(
    arb: str, dlc: str, data: list[str]
) -> None:
    """Any words at all: the server takes them only where they are a frame socketcand's
    grammar allows, and then it is the frame python-can's client writes the same way."""
    try:
        msg = parse_send([arb, dlc, *data])
    except Violation:
        canonical = (
            re.fullmatch(r"[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}", arb)
            and int(arb, 16) <= (0x1FFFFFFF if len(arb) == 8 else 0x7FF)
            and re.fullmatch(r"[0-8]", dlc)
            and len(data) == int(dlc)
            and all(re.fullmatch(r"[0-9A-Fa-f]{1,2}", b) for b in data)
        )
        assert not canonical, (arb, dlc, data)
        return
    assert (msg.arbitration_id, msg.is_extended_id) == (int(arb, 16), len(arb) == 8)
    assert bytes(msg.data) == bytes(int(b, 16) for b in data)
    again = parse_send(convert_can_message_to_ascii_message(msg).strip("<> ").split()[1:])
    assert (again.arbitration_id, again.is_extended_id, again.data) == (
        msg.arbitration_id,
        msg.is_extended_id,
        msg.data,
    )


def test_a_lockstep_run_through_the_server_under_attack_equals_the_offline_loop() -> None:
    """60 sessions held open, 10 that never read, 20 killed with SIGKILL, random bytes, resets,
    an oversized message and malformed frames, in waves, while the controller runs in
    lockstep through the emulator's server: the run's numbers are the offline loop's, to
    the last bit, and the emulator's memory stays put (``scripts/server_attack.py`` runs the
    same against the real-time demo)."""
    from drive.protocol.codec import Codec
    from drive.settings.controller import load_settings
    from scripts.server_attack import run
    from tests.test_hil import offline

    result = run(3.0, "lockstep")
    assert result["run_error"] is None and result["drive_fault"] is None
    assert result["ticks"] == 3000
    assert result["attack_waves"] >= 1
    th1, th2 = offline(load_settings(None, {"duration_s": 3.0}), Codec())
    assert (result["theta1_hat"], result["theta2_hat"]) == (th1, th2)
    server = result["server"]
    waves = result["attack_waves"]
    assert server["violations"] >= 4 * waves  # random bytes, oversized, DLC 300, 12-bit id
    # every session was served or refused with the server's line, none dropped without a word
    # (how many the cap refused depends on how fast the server reaps the last wave's)
    tried = {"held open": 60, "never read": 10, "killed": 20}
    for kind, per_wave in tried.items():
        said = result["sessions"][kind]
        assert set(said) <= {"served", "refused"}, (kind, said)
        assert sum(said.values()) == per_wave * waves, (kind, said)
    assert result["sessions"]["held open"]["served"] >= 60  # the first wave at least: all of it under the cap
    assert result["hostile"]["oversized message"] >= 1
    assert server["clients"] == 0  # every one reaped by the end
    assert result["rss_growth_mib"] < 64


class Dropper:
    """A member of the hub that has the server drop every client once ``after`` frames
    came through it, as the server drops one that does not read."""

    def __init__(self, server: SocketcandServer, after: int) -> None:
        self.server = server
        self.after = after
        self.seen = 0

    def deliver(self, msg: can.Message) -> None:
        self.seen += 1
        if self.seen == self.after:
            for c in list(self.server.clients.values()):
                c._drop(f"does not read: more than {self.server.queue_bytes} bytes queued")


def test_a_controller_the_server_drops_says_so_and_that_its_zero_was_not_delivered(
    capfd: pytest.CaptureFixture[str],
) -> None:
    """It used to blame the drive ("no valid encoder feedback for 50 ms") and believe its
    zero had gone out; python-can's client logged a traceback of the server's error line."""
    from drive.runtime.app import run_controller
    from drive.settings.emulator import load_emulator_settings
    from emulator.bus.hub import LockstepMember
    from emulator.drives.node import DriveNode
    from tests.conftest import EMULATED_MOTOR

    hub = Hub()
    stop = threading.Event()
    server = SocketcandServer(hub, "127.0.0.1", 0).start()
    emulated = load_emulator_settings(None, {"mode": "lockstep"})
    member = LockstepMember(hub, stop)
    node = DriveNode(emulated.per_axis()[0], member.port, emulated.codec, stop=stop)
    member.attach(node)
    hub.join(Dropper(server, after=1500))
    try:
        summary = run_controller(
            None,
            {"duration_s": 3.0, "feedback_wait_s": 5.0, "controller": dict(EMULATED_MOTOR)},
            {"interface": "socketcand", "channel": server.url},
            threading.Event(),
        )
    finally:
        server.close()
    assert summary.error is not None
    assert "SessionEnded: the server ended this connection: does not read: more than 65536 bytes queued" in (
        summary.error
    ), summary.error
    assert summary.zero_torque is not None and summary.zero_torque.startswith(
        "zero torque not delivered: sending "
    ), summary.zero_torque
    assert "SessionEnded: not sent: the server ended this connection" in summary.zero_torque
    assert summary.zero_torque in summary.stop_reason
    assert summary.send_failures >= 1
    assert "Traceback" not in capfd.readouterr().err


def test_a_session_the_server_ends_is_said_on_every_read_and_send_after() -> None:
    """python-can's client would read a closed connection as a silent bus, for ever."""
    from drive.base.bus import open_bus
    from drive.base.socketcand import SessionEnded

    server = SocketcandServer(Hub(), "127.0.0.1", 0).start()
    bus = open_bus({"interface": "socketcand", "channel": server.url})
    try:
        server.close()  # no error line: the socket closes
        with pytest.raises(SessionEnded, match=r"^the server closed the connection$"):
            bus.recv(5.0)
        with pytest.raises(SessionEnded, match=r"^not sent: the server closed the connection$"):
            bus.send(can.Message(arbitration_id=0x101, is_extended_id=False))
    finally:
        bus.shutdown()


def test_a_client_that_sends_and_closes_at_once_has_every_frame_reach_the_bus(
    served: tuple[Hub, SocketcandServer, Recorder],
) -> None:
    """Twenty frames written in one go and the socket closed: 2.7 ms of wire, so most still
    wait for it when the server reads the close. On a real bus a written frame is sent:
    here each reaches the drive, in order."""
    _, server, drive = served
    sends = b"".join(b"< send 1%02X 1 %02X >" % (i, i) for i in range(20))
    sock = raw(server, b"< open emulator >", b"< rawmode >" + sends)
    sock.close()
    until(lambda: len(drive.frames) == 20, "the twenty frames on the bus")
    assert [m.arbitration_id for m in drive.frames] == [0x100 + i for i in range(20)]
    assert [m.data[0] for m in drive.frames] == list(range(20))
