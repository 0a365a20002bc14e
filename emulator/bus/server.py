"""The emulator's bus served to other processes over the socketcand protocol.

socketcand (linux-can) carries CAN frames over TCP as short ASCII messages; python-can's
built-in ``socketcand`` interface is its client, so a controller in another process
joins the emulated drive's bus with ``interface: socketcand`` and no extra package.  The
part of the protocol served here is what a raw-mode client uses: ``< hi >``, ``< open
CHANNEL >``, ``< rawmode >``, ``< send ID DLC B0 .. >`` from the client, ``< frame ID
SECONDS DATA >`` to it, ``< echo >``.  No UDP beacon is sent.

The server lives next to a torque bus, so no client can break it or the drive:

- it binds loopback unless ``allow_remote`` says otherwise (see :mod:`emulator.settings`);
- at most ``max_clients`` clients; one more is told ``< error server full (N of N clients) >`` and closed
  (counted; ``drive`` names it);
- a client must finish its handshake within ``handshake_s``;
- a message is at most :data:`MAX_MESSAGE` bytes; anything that is not the protocol
  (bytes outside a message, a frame not in socketcand's exact syntax, an id out of range, a
  command a raw client does not send) closes the client with ``< error WHY >``: its frame
  is never passed on;
- a client may not send more frames than a CAN bus could carry (:data:`MAX_FRAME_RATE`);
- each client's send queue is capped (``queue_bytes``): a client that does not read is
  disconnected and counted, never waited for, so it cannot hold up the drive;
- a client that closes, resets or dies is reaped at once (its end of the socket closes
  with its process), and a connection that goes silent is found by TCP keepalive.

One thread serves every client and does every socket write: a drive's thread only queues
its frames and wakes it (a thread that wrote to sockets itself would wait for the GIL after
each write while another thread computes).  A drive in lockstep is answered on the
server's thread itself, and each client's queue goes out in one send per turn.
"""

from __future__ import annotations

import contextlib
import errno
import re
import selectors
import socket
import threading
import time
from collections import Counter, deque
from enum import Enum
from typing import Any

import can

from drive.errors import ConfigError
from emulator.bus.hub import Hub

MAX_MESSAGE = 128  # bytes from '<' to '>': the longest valid one is about 50
MAX_FRAME_RATE = 20_000.0  # frames/s a client may send: above a 1 Mbit/s bus's ~17,000
FRAME_BURST = 2_000.0  # frames a client may send at once before the rate applies
TURN_S = 0.001  # a turn reads floods this long at most (see _serve)
SERVE_EVERY_S = 0.0005  # reads at most this long before the bus and the clients are served
FLOODER_FLUSH_S = 0.005  # how often a client whose transmit queue is full is sent its frames
READ_SIZE = 8192  # bytes read from a client at once: about 270 frames, well under a ms of parsing
KEEPALIVE = {"TCP_KEEPIDLE": 5, "TCP_KEEPINTVL": 1, "TCP_KEEPCNT": 3}


def error_text(reason: str) -> str:
    """``reason`` fit for ``< error TEXT >``: no '<' or '>', so that a client may split the
    stream on them (socketcand's own messages never hold one)."""
    return reason.replace("<", "(").replace(">", ")")


class Handshake(Enum):
    """Where a client is in socketcand's handshake: greeted, its bus opened, in raw mode."""

    HELLO = "hello"
    OPEN = "open"
    RAW = "raw"


class Violation(Exception):
    """What a client sent is not the protocol; the message says what was expected."""


class Goodbye(Exception):
    """The client closed its session in its protocol's own way (a WebSocket close)."""


def format_frame(msg: can.Message) -> bytes:
    """``< frame ID SECONDS.MICROSECONDS DATA >`` as socketcand sends it."""
    arb = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"< frame {arb} {msg.timestamp:.6f} {bytes(msg.data).hex().upper()} >".encode("ascii")


_ID = re.compile(r"[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}")  # socketcand: 3 digits standard, 8 extended
ID_MAX = (0x7FF, 0x1FFFFFFF)  # the largest id, standard and extended
_BYTE = re.compile(r"[0-9A-Fa-f]{1,2}")
# a send as python-can writes it (one space apart); anything else takes parse_send's way
_FAST_SEND = re.compile(rb" send ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}) ([0-8])((?: [0-9A-Fa-f]{1,2})*) ")


def parse_send(words: list[str]) -> can.Message:
    """The frame of ``send ID DLC B0 B1 ..`` (``words`` after ``send``), checked against
    socketcand's own grammar: hex digits only (no sign, no ``0x``, no ``_``, which Python's
    ``int`` would take), an id of 3 digits (standard) or 8 (extended), a DLC of one digit
    0 to 8 and that many bytes of one or two digits."""
    if len(words) < 2:
        raise Violation("send: expected ID DLC and the data bytes")
    arb_text, dlc_text, *data_text = words
    if not _ID.fullmatch(arb_text):
        raise Violation(f"send: id {arb_text!r} is not 3 hex digits (standard) or 8 (extended)")
    if len(dlc_text) != 1 or dlc_text not in "012345678":
        raise Violation(f"send: DLC {dlc_text!r} is not one digit 0 to 8")
    for byte in data_text:
        if not _BYTE.fullmatch(byte):
            raise Violation(f"send: data byte {byte!r} is not one or two hex digits")
    extended = len(arb_text) == 8
    arb = int(arb_text, 16)
    check_send(arb_text, arb, extended, int(dlc_text), len(data_text))
    data = bytes(int(byte, 16) for byte in data_text)
    return can.Message(arbitration_id=arb, is_extended_id=extended, data=data, timestamp=time.time())


def check_send(arb_text: str, arb: int, extended: bool, dlc: int, count: int) -> None:
    """What the grammar leaves to check of a ``send``, for the fast path and the words' parse
    alike: the id within its range, as many data bytes as the DLC says; raises Violation."""
    if arb > ID_MAX[extended]:
        raise Violation(f"send: id {arb_text} out of range (at most {ID_MAX[extended]:X})")
    if count != dlc:
        raise Violation(f"send: DLC {dlc} with {count} data bytes (as many as the DLC says)")


class Client:
    """One connection: its protocol state, its queue of bytes to send, its frame budget.

    A protocol is a subclass (:class:`emulator.bus.remote.RemoteClient`): the server
    takes the class, and the class says how a frame goes out and what its URL's scheme is.
    """

    SCHEME = "socketcand"  # the URL's scheme, as python-can's interface of the same name takes it
    trusted = False  # a drive's link (attached, not accepted): not one of the clients counted
    format = staticmethod(format_frame)  # a frame as this protocol sends it

    def __init__(self, server: SocketcandServer, sock: socket.socket, name: str = "client") -> None:
        self.server = server
        self.sock = sock
        self.name = name  # how the bus's report names its frames
        self.queue_bytes = server.queue_bytes  # queued for it beyond this, and it is dropped
        self.fileno = sock.fileno()
        self.state = Handshake.HELLO
        self.opened_at = self.raw_at = time.monotonic()
        self.inbuf = b""
        # frames for it are appended by whichever thread delivers them (deque appends are
        # atomic: no lock, so a drive's thread never waits on the server's sends); the
        # server's thread moves them to outbuf and sends; queued - sent is what waits
        self.pending: deque[bytes] = deque()
        self.outbuf = bytearray()
        self.queued = 0
        self.sent = 0
        self.closed = False
        self.drop_reason = ""  # set by a writer on another thread; the server closes
        self.held = False  # raw mode answered, frames held until the client speaks (below)
        self.writing = False  # the server watches the socket for room
        self.paused = False  # its transmit queue on the bus is full: its socket is not read
        self.watched = True  # its socket is registered with the server's selector
        self.writable = False  # select said its full socket has room again
        self.flushed_at = 0.0  # when its queue was last sent
        self.tokens = FRAME_BURST
        self.refill_at = time.monotonic()

    # --- to the client ------------------------------------------------------------------

    def write(self, data: bytes) -> None:
        """Queue ``data``, up to the cap; the server's thread sends it (all socket writes are
        its own: a drive's thread that wrote to sockets itself would wait for the GIL after
        each one)."""
        if self.closed or self.drop_reason:
            return
        self.pending.append(data)
        self.queued += len(data)
        if self.queued - self.sent > self.queue_bytes:
            self._drop(f"does not read: more than {self.queue_bytes} bytes queued")
            return
        self.server.dirty()

    def deliver(self, msg: can.Message) -> None:
        self.write(self.server.formatted(msg))

    def flush(self) -> bool:
        """Send what the socket takes (the server's thread alone); whether some is left for
        when it can take more."""
        if self.closed or self.held:
            return False
        pending, out = self.pending, self.outbuf
        while pending:
            out += pending.popleft()
        if not out:
            return False
        try:
            sent = self.sock.send(out)
        except BlockingIOError:
            return True
        except OSError as exc:
            self._drop(f"send failed: {exc.strerror}")
            return False
        del out[:sent]
        self.sent += sent
        return bool(out)

    def _drop(self, reason: str) -> None:
        self.drop_reason = reason
        self.server.wake()

    # --- from the client ----------------------------------------------------------------

    def take(self, data: bytes) -> None:
        """Handle what the socket gave, up to where this client's transmit queue on the bus
        is full: the rest waits (and its socket is not read meanwhile, so a flood is held
        back in its own TCP stream, as socketcand's blocking write to a full CAN socket
        holds it); raises Violation."""
        buf = self.inbuf + data if self.inbuf else data
        pos, n = 0, len(buf)
        hub = self.server.hub
        while pos < n:
            start = buf.find(b"<", pos)
            if start < 0:
                if buf[pos:].strip():
                    raise Violation("bytes outside a message")
                pos = n
                break
            if buf[pos:start].strip():
                raise Violation("bytes outside a message")
            end = buf.find(b">", start)
            if end < 0:
                if n - start > MAX_MESSAGE:
                    raise Violation(f"a message longer than {MAX_MESSAGE} bytes")
                pos = start
                break
            if end - start > MAX_MESSAGE:
                raise Violation(f"a message longer than {MAX_MESSAGE} bytes")
            if self.state is Handshake.RAW and not hub.room(self):
                self.paused = True
                pos = start
                break
            pos = end + 1
            fast = _FAST_SEND.fullmatch(buf, start + 1, end) if self.state is Handshake.RAW else None
            if fast is not None:  # python-can's own spelling, taken without the words' parse
                arb_text, dlc, data = fast.groups()
                payload = bytes(int(b, 16) for b in data.split())
                arb, extended = int(arb_text, 16), len(arb_text) == 8
                check_send(arb_text.decode(), arb, extended, dlc[0] - 48, len(payload))
                self.transmit(arb, extended, payload)
                continue
            try:
                text = buf[start + 1 : end].decode("ascii")
            except UnicodeDecodeError:
                raise Violation("bytes that are not ASCII") from None
            self.command(text.split())
        self.inbuf = buf[pos:]

    def command(self, words: list[str]) -> None:
        if not words:
            raise Violation("an empty message")
        verb, args = words[0], words[1:]
        server = self.server
        if self.state is Handshake.HELLO:
            if verb != "open" or len(args) != 1:
                raise Violation("expected 'open CHANNEL' first")
            if args[0] != server.channel:
                raise Violation(f"could not open bus '{args[0]}': this server serves '{server.channel}'")
            self.state = Handshake.OPEN
            self.write(b"< ok >")
            return
        if verb == "echo" and not args:
            self.write(b"< echo >")
            return
        if self.state is Handshake.OPEN and verb == "rawmode" and not args:
            self.state = Handshake.RAW
            self.raw_at = time.monotonic()
            # python-can's client reads this answer alone (one recv, compared whole): frames
            # are held back until it speaks, or briefly for one that only listens
            self.write(b"< ok >")
            self.flush()  # now, alone; frames follow once it has been read
            self.held = True
            server.hub.join(self)
            return
        if verb == "send":
            msg = parse_send(args)
            self.transmit(msg.arbitration_id, msg.is_extended_id, bytes(msg.data))
            return
        raise Violation(f"'{verb}' is not served here (raw mode only: open, rawmode, send, echo)")

    def transmit(
        self, arb: int, extended: bool, data: bytes, fd: bool = False, brs: bool = False, esi: bool = False
    ) -> None:
        """A frame of this client's, checked, onto the bus."""
        if self.held:
            self.release()
        self.spend()
        server = self.server
        if fd and not server.hub.fd:
            raise Violation(
                f"a CAN FD frame (0x{arb:X}) on the emulator's classic bus (serve.data_bitrate makes it FD)"
            )
        msg = can.Message(
            arbitration_id=arb,
            is_extended_id=extended,
            data=data,
            timestamp=time.time(),
            is_fd=fd,
            bitrate_switch=brs,
            error_state_indicator=esi,
        )
        if server.hub.send(msg, self):
            server.frames_in += 1
        else:  # its transmit queue is full, as a CAN socket's write fails with ENOBUFS
            server.counts["frames_refused"] += 1

    def release(self) -> None:
        self.held = False
        self.server.dirty()

    @staticmethod
    def refusal(reason: str) -> bytes:
        """What a client the server cannot take is told before it is closed."""
        return f"< error {error_text(reason)} >".encode("ascii", "replace")

    def greet(self) -> None:
        """What the server says first (socketcand: ``< hi >``)."""
        self.write(b"< hi >")

    def goodbye(self, reason: str) -> bytes:
        """What the server says as it closes the client for ``reason``."""
        return f"< error {error_text(reason)} >".encode("ascii", "replace")

    def spend(self) -> None:
        now = time.monotonic()
        self.tokens = min(FRAME_BURST, self.tokens + (now - self.refill_at) * MAX_FRAME_RATE)
        self.refill_at = now
        if self.tokens < 1.0:
            raise Violation(f"more than {MAX_FRAME_RATE:.0f} frames/s (no CAN bus carries that)")
        self.tokens -= 1.0


class SocketcandServer:
    """The socketcand server of the emulator's :class:`Hub`, on its own thread."""

    def __init__(
        self,
        hub: Hub,
        host: str,
        port: int,
        channel: str = "emulator",
        max_clients: int = 16,
        queue_bytes: int = 65536,
        handshake_s: float = 2.0,
        hold_s: float = 0.2,
        client_class: type[Client] = Client,
    ) -> None:
        """``client_class``: the protocol, socketcand's (:class:`Client`) or another's
        (python-can-remote's WebSocket protocol, which carries CAN FD:
        :class:`emulator.bus.remote.RemoteClient`)."""
        self.client_class = client_class
        self._format = client_class.format
        self.hub = hub
        self.channel = channel
        self.max_clients = max_clients
        self.queue_bytes = queue_bytes
        self.handshake_s = handshake_s
        self.hold_s = hold_s
        self.counts: Counter[str] = Counter()  # accepted, refused, dropped_slow, violations, reaped
        self.reasons: Counter[str] = Counter()  # why clients were closed by the server
        self.frames_in = 0
        self.max_turn_s = 0.0  # the longest the thread took between two waits: what it adds to a frame
        try:
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            self.listener = socket.create_server((host, port), family=family, backlog=64)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(f"serve: port {port} on {host} is already in use") from None
            raise ConfigError(f"serve: cannot listen on {host}:{port}: {exc.strerror}") from None
        self.listener.setblocking(False)
        self.host = host
        self.port = int(self.listener.getsockname()[1])
        # select(2), not the default epoll: the loop waits for the wire to free for the next
        # frame, a frame's bits (0.1 ms at 1 Mbit/s), and epoll rounds a timeout up to whole
        # milliseconds, which held each frame queued behind another a millisecond (the
        # second of two drives' answers to a SYNC read 1.4 ms after it); select keeps
        # microseconds, and the server has a few sockets (max_clients)
        self.selector: selectors.BaseSelector = selectors.SelectSelector()
        self.selector.register(self.listener, selectors.EVENT_READ, None)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.selector.register(self._wake_r, selectors.EVENT_READ, "wake")
        self.clients: dict[int, Client] = {}  # and the drives' links (:meth:`attach`)
        self.links = 0
        self._formatted_msg: can.Message | None = None  # the last frame delivered, and its text
        self._formatted = b""
        self._woken = threading.Event()  # a wake-up byte is on its way: no need for another
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="socketcand", daemon=True)

    @property
    def url(self) -> str:
        """What ``drive`` takes as the channel of ``interface: socketcand``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.client_class.SCHEME}://{host}:{self.port}/{self.channel}"

    def attach(self, link: Client) -> None:
        """Serve a trusted member, a drive's link (:mod:`emulator.bus.link`), as a client
        already on the bus; before :meth:`start`."""
        self.clients[link.fileno] = link
        self.links += 1
        self.selector.register(link.sock, selectors.EVENT_READ, link)
        self.hub.join(link)

    def start(self) -> SocketcandServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self.wake()
        if self._thread.ident is not None:  # started
            self._thread.join(timeout=5.0)
        for client in list(self.clients.values()):
            self._close(client, "")
        self.selector.close()
        self.listener.close()
        self._wake_r.close()
        self._wake_w.close()

    def report(self) -> dict[str, Any]:
        return {
            **{k: self.counts[k] for k in ("accepted", "refused", "dropped_slow", "violations", "reaped")},
            "frames_refused": self.counts["frames_refused"],  # a client's transmit queue full
            "clients": len(self.clients) - self.links,
            "frames_from_clients": self.frames_in,
            "max_turn_ms": round(self.max_turn_s * 1e3, 3),
            "closed_because": dict(self.reasons.most_common(8)),
        }

    # --- called from other threads ------------------------------------------------------

    def formatted(self, msg: can.Message) -> bytes:
        """``msg`` as every client is sent it, formatted once for all of them."""
        if msg is not self._formatted_msg:
            self._formatted_msg, self._formatted = msg, self._format(msg)
        return self._formatted

    def wake(self) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            self._wake_w.send(b"\0")

    def dirty(self) -> None:
        """Some client has bytes to send: the server's thread flushes them at its next turn."""
        if threading.current_thread() is not self._thread and not self._woken.is_set():
            self._woken.set()
            self.wake()

    # --- the server's thread ------------------------------------------------------------

    def _serve(self) -> None:
        hub = self.hub
        hub.runner = threading.get_ident()  # this loop runs the bus: a frame from elsewhere wakes it
        hub.on_wait = self.dirty
        while not self._stop.is_set():
            due = hub.due_in()  # the bus's next frame, where this loop runs the bus
            self._turn(self.selector.select(timeout=0.1 if due is None else min(0.1, due)))

    def _turn(self, ready: list[tuple[selectors.SelectorKey, int]]) -> None:
        """What select said is ready: read, then the bus and the clients served."""
        hub = self.hub
        began = served = time.perf_counter()
        # the drives' links and the clients with nothing waiting for the wire first, then
        # the ones that flood it; once the turn has run TURN_S, a flooder is left for the
        # next turn (select says it again), so that a frame of a drive's or of the
        # controller's that comes meanwhile waits a turn of TURN_S, not every flood's read
        ready.sort(key=self._urgency)
        for key, events in ready:
            # many clients' reads at once (a flood's first writes): the bus and every
            # client are served between them, so none waits for all of them
            if time.perf_counter() - served > SERVE_EVERY_S:
                hub.advance()
                self._flush()
                served = time.perf_counter()
            if key.data is None:
                self._accept()
            elif key.data == "wake":
                with contextlib.suppress(BlockingIOError, OSError):
                    while self._wake_r.recv(4096):
                        pass
                # after draining: a writer that saw the flag still set queued its bytes
                # before this, so the flush below sends them; one that sees it clear wakes us
                self._woken.clear()
            else:
                if events & selectors.EVENT_WRITE:
                    key.data.writable = True
                if events & selectors.EVENT_READ:
                    if time.perf_counter() - began > TURN_S and hub.backlog(key.data):
                        continue
                    self._read(key.data)
        hub.advance()
        self._resume(began)
        self._flush()
        self._housekeeping()
        turn = time.perf_counter() - began
        if turn > self.max_turn_s:
            self.max_turn_s = turn

    def _flush(self) -> None:
        """Every client's queued bytes, one send each; a socket that takes only part of
        them is watched for room."""
        now = time.monotonic()
        for client in list(self.clients.values()):
            due = bool(client.pending or client.outbuf)
            if due and client.paused:  # it floods the bus: it is sent what it is due less often
                due = now - client.flushed_at >= FLOODER_FLUSH_S
            # one whose socket was full is tried again only once select says it has room
            if due and not client.closed and (not client.writing or client.writable):
                client.flushed_at = now
                client.writable = False
                left = client.flush()
                if left != client.writing:
                    client.writing = left
                    self._watch(client)

    def _housekeeping(self) -> None:
        now = time.monotonic()
        for client in list(self.clients.values()):
            if client.drop_reason:
                self.counts["dropped_slow"] += client.drop_reason.startswith("does not read")
                self._close(client, client.drop_reason, tell=True)  # its queue is dropped, not the line
            elif client.state is not Handshake.RAW and now - client.opened_at > self.handshake_s:
                self.counts["violations"] += 1
                self._close(client, f"no handshake within {self.handshake_s:g} s", tell=True)
            elif client.held and now - client.raw_at > self.hold_s:
                client.release()

    def _watch(self, client: Client) -> None:
        """Watch its socket for what is due: bytes to read unless it is paused, room to
        write while bytes wait; neither, and it is not watched."""
        events = (0 if client.paused else selectors.EVENT_READ) | (
            selectors.EVENT_WRITE if client.writing else 0
        )
        with contextlib.suppress(KeyError, ValueError, OSError):
            if events == 0:
                self.selector.unregister(client.sock)
            elif client.watched:
                self.selector.modify(client.sock, events, client)
            else:
                self.selector.register(client.sock, events, client)
        client.watched = events != 0

    def _urgency(self, ready: tuple[selectors.SelectorKey, int]) -> int:
        """The order of a turn's reads: the server's own sockets, then by frames waiting."""
        data = ready[0].data
        return -1 if data is None or data == "wake" else self.hub.backlog(data)

    def _resume(self, began: float) -> None:
        """Clients held back by a full transmit queue read on once it has room, the least
        behind first, while the turn (from ``began``) has time left."""
        hub = self.hub
        for client in sorted(self.clients.values(), key=hub.backlog):
            if time.perf_counter() - began > TURN_S:
                return
            if client.paused and hub.room(client):
                client.paused = False
                try:
                    client.take(b"")
                except Violation as exc:
                    self.counts["violations"] += 1
                    self._close(client, str(exc), tell=True)
                    continue
                self._watch(client)

    def _accept(self) -> None:
        while True:
            try:
                sock, peer = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # out of file descriptors, say: try again at the next wake-up
                return
            if len(self.clients) - self.links >= self.max_clients:
                self._reap_gone()
            if len(self.clients) - self.links >= self.max_clients:
                self.counts["refused"] += 1
                with contextlib.suppress(OSError):
                    sock.setblocking(False)
                    full = f"{self.max_clients} of {self.max_clients} clients"
                    sock.send(self.client_class.refusal(f"server full ({full})"))
                sock.close()
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # the kernel's buffer small too, so a client that does not read is found in seconds
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.queue_bytes)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
            for name, value in KEEPALIVE.items():
                if hasattr(socket, name):
                    sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)
            client = self.client_class(self, sock, f"client :{peer[1]}")
            self.clients[client.fileno] = client
            self.counts["accepted"] += 1
            self.selector.register(sock, selectors.EVENT_READ, client)
            client.greet()

    def _reap_gone(self) -> None:
        """Close the clients whose peer has gone and is not yet read as gone: a client that
        left in the same wake-up as another arrives (a probe and then the real session, as
        ``drive`` opens one), or a paused flooder, is not one of a full server's clients."""
        for client in list(self.clients.values()):
            try:
                gone = client.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # a reset
                gone = True
            if gone:
                self.counts["reaped"] += 1
                self._close(client, "closed by the client")

    def _read(self, client: Client) -> None:
        try:
            data = client.sock.recv(READ_SIZE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:  # a reset: the peer is gone
            self.counts["reaped"] += 1
            self._close(client, f"connection {exc.strerror or 'reset'}")
            return
        if not data:
            self.counts["reaped"] += 1
            self._close(client, "closed by the client")
            return
        try:
            client.take(data)
        except Violation as exc:
            self.counts["violations"] += 1
            self._close(client, str(exc), tell=True)
            return
        except Goodbye:
            self.counts["reaped"] += 1
            self._close(client, "closed by the client")
            return
        if client.paused:
            self._watch(client)

    def _close(self, client: Client, reason: str, tell: bool = False) -> None:
        if client.closed:
            return
        self.hub.leave(client)
        client.closed = True
        self.links -= client.trusted
        client.pending.clear()
        client.outbuf.clear()
        if tell:
            with contextlib.suppress(OSError):
                client.sock.send(client.goodbye(reason))
        if reason:
            self.reasons[reason.split(":")[0]] += 1
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.selector.unregister(client.sock)
        client.sock.close()
        self.clients.pop(client.fileno, None)
