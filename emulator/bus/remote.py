"""A client of the emulator's server over python-can-remote's protocol, which carries
CAN FD: ``serve: {protocol: remote}``; the controller joins with python-can-remote's
interface (``pip install python-can-remote``; ``-i remote -c ws://127.0.0.1:PORT/emulator``).

socketcand's raw mode has no CAN FD frame (linux-can/socketcand issue 12, open since
2020), so an FD bus is served this way: a WebSocket (RFC 6455) with the subprotocol
``can.binary+json.v1``.  The client's first message, text, is ``{"type": "bus_request",
"payload": {"config": ...}}``, answered ``{"type": "bus_response", "payload":
{"channel_info": ...}}``; then each frame, either way, is a binary message: a byte 1, then
big-endian timestamp (double), arbitration id (uint32), DLC (uint8) and flags (uint8:
extended 0x1, remote 0x2, error 0x4, FD 0x8, BRS 0x10, ESI 0x20), then the data.  A
JSON ``message`` event is taken too.  Everything else the server's rules for a client
hold as for socketcand (:mod:`emulator.bus.server`): whatever is not the protocol closes the
client, with a close frame that says why.
"""

from __future__ import annotations

import base64
import hashlib
import json
import struct
from typing import Any

import can
from can.util import dlc2len, len2dlc

from emulator.bus.server import ID_MAX, Client, Goodbye, Handshake, Violation

SUBPROTOCOL = "can.binary+json.v1"
GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455's, for the accept key
MAX_REQUEST = 4096  # bytes of the HTTP upgrade request
MAX_PAYLOAD = 4096  # bytes of one WebSocket message: a frame is at most 79, a bus request a few hundred
HEAD = struct.Struct(">dIBB")  # timestamp, arbitration id, DLC, flags
EXTENDED, REMOTE, ERROR, FD, BRS, ESI = 0x1, 0x2, 0x4, 0x8, 0x10, 0x20
TEXT, BINARY, CLOSE, PING, PONG = 0x1, 0x2, 0x8, 0x9, 0xA
MESSAGE_KEYS = {"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame"}
MESSAGE_KEYS |= {"dlc", "data", "is_fd", "bitrate_switch", "error_state_indicator"}


def frame(opcode: int, payload: bytes) -> bytes:
    """A WebSocket frame from the server: final, unmasked."""
    n = len(payload)
    if n <= 125:
        head = bytes([0x80 | opcode, n])
    elif n <= 0xFFFF:
        head = bytes([0x80 | opcode, 126]) + struct.pack(">H", n)
    else:
        head = bytes([0x80 | opcode, 127]) + struct.pack(">Q", n)
    return head + payload


def binary(msg: can.Message) -> bytes:
    """``msg`` in python-can-remote's binary form (after its type byte): :data:`HEAD`, then
    as many data bytes as its length says (so a stream of them needs no other framing)."""
    flags = (
        (EXTENDED if msg.is_extended_id else 0)
        | (REMOTE if msg.is_remote_frame else 0)
        | (FD if msg.is_fd else 0)
        | (BRS if msg.bitrate_switch else 0)
        | (ESI if msg.error_state_indicator else 0)
    )
    data = bytes(msg.data)
    return HEAD.pack(msg.timestamp, msg.arbitration_id, len(data), flags) + data


def from_binary(buf: bytes, offset: int = 0) -> can.Message:
    """The frame :func:`binary` wrote at ``offset`` of ``buf`` (trusted: no check)."""
    stamp, arb, length, flags = HEAD.unpack_from(buf, offset)
    start = offset + HEAD.size
    return can.Message(
        timestamp=stamp,
        arbitration_id=arb,
        is_extended_id=bool(flags & EXTENDED),
        is_remote_frame=bool(flags & REMOTE),
        is_fd=bool(flags & FD),
        bitrate_switch=bool(flags & BRS),
        error_state_indicator=bool(flags & ESI),
        data=buf[start : start + length],
    )


def remote_frame(msg: can.Message) -> bytes:
    """``msg`` as every client is sent it: one binary message."""
    return frame(BINARY, b"\x01" + binary(msg))


def accept_key(key: str) -> str:
    return base64.b64encode(hashlib.sha1(key.encode("ascii") + GUID).digest()).decode("ascii")


class RemoteClient(Client):
    """One WebSocket client: the upgrade, the bus request, then frames."""

    SCHEME = "ws"  # python-can-remote's interface, remote, takes ws:// URLs
    format = staticmethod(remote_frame)

    @staticmethod
    def refusal(reason: str) -> bytes:
        return f"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nX-Reason: {reason}\r\n\r\n".encode()

    def greet(self) -> None:
        """Nothing: the client speaks first (its upgrade request)."""

    def goodbye(self, reason: str) -> bytes:
        if self.state is Handshake.HELLO:  # still HTTP: a 400 that says why
            return f"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nX-Reason: {reason}\r\n\r\n".encode()
        text = reason.encode("utf-8")[:120]  # a close frame's payload is at most 125 bytes
        return frame(CLOSE, struct.pack(">H", 1002) + text)

    def take(self, data: bytes) -> None:
        buf = self.inbuf + data if self.inbuf else data
        if self.state is Handshake.HELLO:
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                if len(buf) > MAX_REQUEST:
                    raise Violation(f"an upgrade request longer than {MAX_REQUEST} bytes")
                self.inbuf = buf
                return
            self._upgrade(buf[:end])
            buf = buf[end + 4 :]
        pos = 0
        while True:
            if self.state is Handshake.RAW and not self.server.hub.room(self):
                self.paused = True
                break
            got = self._message(buf, pos)
            if got is None:
                break
            pos, opcode, payload = got
            self._handle(opcode, payload)
        self.inbuf = buf[pos:]

    def _upgrade(self, request: bytes) -> None:
        try:
            lines = request.decode("ascii").split("\r\n")
        except UnicodeDecodeError:
            raise Violation("an upgrade request that is not ASCII") from None
        words = lines[0].split()
        if len(words) != 3 or words[0] != "GET" or not words[2].startswith("HTTP/1."):
            raise Violation("expected a WebSocket upgrade (GET ... HTTP/1.1)")
        path = words[1].strip("/")
        if path not in ("", self.server.channel):
            raise Violation(f"could not open bus '{path}': this server serves '{self.server.channel}'")
        headers = {}
        for line in lines[1:]:
            name, sep, value = line.partition(":")
            if not sep:
                raise Violation(f"a header without ':' in the upgrade request: {line[:40]!r}")
            headers[name.strip().lower()] = value.strip()
        if headers.get("upgrade", "").lower() != "websocket" or "sec-websocket-key" not in headers:
            raise Violation("expected Upgrade: websocket and a Sec-WebSocket-Key")
        if headers.get("sec-websocket-version") != "13":
            raise Violation("expected Sec-WebSocket-Version: 13")
        offered = [p.strip() for p in headers.get("sec-websocket-protocol", "").split(",")]
        if SUBPROTOCOL not in offered:
            raise Violation(f"expected the subprotocol {SUBPROTOCOL} (python-can-remote's binary one)")
        self.write(
            (
                "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Accept: {accept_key(headers['sec-websocket-key'])}\r\n"
                f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
            ).encode("ascii")
        )
        self.state = Handshake.OPEN

    @staticmethod
    def _message(buf: bytes, pos: int) -> tuple[int, int, bytes] | None:
        """The next whole WebSocket message from ``pos``: (where the next starts, opcode,
        unmasked payload); None until it is all here."""
        if len(buf) - pos < 2:
            return None
        b1, b2 = buf[pos], buf[pos + 1]
        if b1 & 0x70:
            raise Violation("a WebSocket frame with reserved bits set (no extension was agreed)")
        if not b1 & 0x80:
            raise Violation("a fragmented WebSocket message (each frame here is whole)")
        if not b2 & 0x80:
            raise Violation("an unmasked WebSocket frame from a client (RFC 6455, 5.1)")
        n, at = b2 & 0x7F, pos + 2
        if n >= 126:
            size = 2 if n == 126 else 8
            if len(buf) - at < size:
                return None
            n = int.from_bytes(buf[at : at + size], "big")
            at += size
        if n > MAX_PAYLOAD:
            raise Violation(f"a WebSocket message of {n} bytes (at most {MAX_PAYLOAD})")
        if len(buf) - at < 4 + n:
            return None
        mask = buf[at : at + 4]
        at += 4
        masked = buf[at : at + n]
        payload = bytes(b ^ mask[i & 3] for i, b in enumerate(masked))
        return at + n, b1 & 0x0F, payload

    def _handle(self, opcode: int, payload: bytes) -> None:
        if opcode == PING:
            self.write(frame(PONG, payload))
            return
        if opcode == CLOSE:
            raise Goodbye
        if self.state is Handshake.OPEN:
            event = self._event(opcode, payload)
            if event.get("type") != "bus_request":
                raise Violation("expected a bus_request first")
            info = f"emulator bus ({'CAN FD' if self.server.hub.fd else 'classic CAN'})"
            self.write(
                frame(TEXT, json.dumps({"type": "bus_response", "payload": {"channel_info": info}}).encode())
            )
            self.state = Handshake.RAW
            self.server.hub.join(self)
            return
        if opcode == BINARY:
            self._binary(payload)
            return
        event = self._event(opcode, payload)
        if event.get("type") != "message" or not isinstance(event.get("payload"), dict):
            raise Violation(f"'{event.get('type')}' is not served here (frames only)")
        self._json_frame(event["payload"])

    @staticmethod
    def _event(opcode: int, payload: bytes) -> dict[str, Any]:
        if opcode != TEXT:
            raise Violation(f"a WebSocket message of opcode {opcode} where a text event was due")
        try:
            event = json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            raise Violation("a text message that is not JSON") from None
        if not isinstance(event, dict):
            raise Violation("an event that is not a JSON object")
        return event

    def _binary(self, payload: bytes) -> None:
        if len(payload) < 1 + HEAD.size or payload[0] != 1:
            raise Violation("a binary message that is not a CAN frame (type 1, then 14 bytes)")
        _, arb, dlc, flags = HEAD.unpack_from(payload, 1)
        data = payload[1 + HEAD.size :]
        self._frame(arb, dlc, flags, data)

    def _json_frame(self, p: dict[str, Any]) -> None:
        if set(p) - MESSAGE_KEYS:
            raise Violation(f"a message with keys it cannot have: {sorted(set(p) - MESSAGE_KEYS)[:3]}")
        try:
            arb, data = int(p["arbitration_id"]), bytes(p.get("data", []))
        except (KeyError, TypeError, ValueError):
            raise Violation("a message without a valid arbitration_id and data") from None
        flags = (
            (EXTENDED if p.get("is_extended_id") else 0)
            | (REMOTE if p.get("is_remote_frame") else 0)
            | (ERROR if p.get("is_error_frame") else 0)
            | (FD if p.get("is_fd") else 0)
            | (BRS if p.get("bitrate_switch") else 0)
            | (ESI if p.get("error_state_indicator") else 0)
        )
        self._frame(arb, int(p.get("dlc", len(data))), flags, data)

    def _frame(self, arb: int, dlc: int, flags: int, data: bytes) -> None:
        if flags & (REMOTE | ERROR):
            raise Violation("a remote or error frame from a client (only data frames are sent here)")
        extended, fd = bool(flags & EXTENDED), bool(flags & FD)
        if arb > ID_MAX[extended]:
            raise Violation(f"id {arb:X} out of range (at most {ID_MAX[extended]:X})")
        n = len(data)
        if dlc != n:
            raise Violation(f"DLC {dlc} with {n} data bytes")
        if n > (64 if fd else 8) or (fd and dlc2len(len2dlc(n)) != n):
            raise Violation(f"{n} data bytes is no {'CAN FD' if fd else 'classic'} frame's length")
        self.transmit(arb, extended, data, fd, bool(flags & BRS), bool(flags & ESI))
