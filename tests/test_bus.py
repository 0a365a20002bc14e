"""The emulator's bus as a CAN bus: one frame on the wire at a time at its bitrate, the
lowest id first, each member's transmit queue bounded.  Bus time is a simulated clock here:
each rule to the nanosecond, no thread woken."""

from __future__ import annotations

import can
import pytest

from drive.protocol.busload import fd_frame_bits, frame_bits
from emulator.bus.hub import Hub, arbitration_key
from tests.iso11898 import FD_LENGTHS, classic_bits, fd_bits


class Clock:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


class Member:
    def __init__(self, name: str) -> None:
        self.name = name
        self.got: list[tuple[int, int]] = []  # (bus time, id)
        self.clock: Clock | None = None

    def deliver(self, msg: can.Message) -> None:
        assert self.clock is not None
        self.got.append((self.clock.ns, msg.arbitration_id))


def frame(arb: int, extended: bool = False, dlc: int = 8) -> can.Message:
    return can.Message(arbitration_id=arb, is_extended_id=extended, data=bytes(dlc))


FRAME_NS = classic_bits(8)[1] * 1000  # an 8-byte 11-bit frame at 1 Mbit/s, worst case: 135 us


@pytest.mark.parametrize("extended", [False, True])
def test_a_frame_s_bits_are_iso_11898_1_s_field_by_field(extended: bool) -> None:
    """The bus load and the wire's timing count a frame's bits as the standard's fields add
    up (tests/iso11898.py), classic and FD, every length, both id formats."""
    for length in range(9):
        assert frame_bits(length, extended) == classic_bits(length, extended), length
    for length in FD_LENGTHS:
        assert fd_frame_bits(length, extended) == fd_bits(length, extended), length
    assert classic_bits(8) == (111, 135) and fd_bits(64) == (33, 679)  # counted by hand too


Bus = tuple[Hub, Clock, Member, Member, Member]


@pytest.fixture
def bus() -> Bus:
    clock = Clock()
    hub = Hub(1_000_000, tx_queue=4, clock=clock)  # run by the test's thread
    members = [Member(n) for n in ("controller", "flood", "listener")]
    for m in members:
        m.clock = clock
        hub.join(m)
    return hub, clock, *members


def pump(hub: Hub, clock: Clock, until: int) -> None:
    """The wire's thread, as it runs at each moment the wire frees."""
    while clock.ns < until and hub.due_in() is not None:
        clock.ns = min(until, max(clock.ns + 1, hub.free_at))
        hub.advance()


def test_a_frame_to_an_idle_wire_goes_at_once_and_holds_it_for_its_bits(bus: Bus) -> None:
    hub, clock, controller, flood, listener = bus
    assert hub.send(frame(0x101), controller)
    assert listener.got == [(0, 0x101)] and flood.got == [(0, 0x101)] and controller.got == []
    assert hub.free_at == FRAME_NS
    assert hub.send(frame(0x102), flood)  # the wire is busy: it waits
    assert listener.got == [(0, 0x101)]
    pump(hub, clock, 10 * FRAME_NS)
    assert listener.got[1] == (FRAME_NS, 0x102)


def test_a_flood_of_higher_ids_delays_a_frame_by_the_one_on_the_wire_at_most(bus: Bus) -> None:
    hub, clock, controller, flood, listener = bus
    for _ in range(5):  # the first goes on the wire at once, four wait
        assert hub.send(frame(0x7FF), flood)
    assert not hub.send(frame(0x7FF), flood)  # its queue is full: refused, to it alone
    clock.ns = FRAME_NS // 3  # the first 0x7FF is on the wire
    assert hub.send(frame(0x101), controller)
    pump(hub, clock, 20 * FRAME_NS)
    order = [arb for _, arb in listener.got]
    assert order == [0x7FF, 0x101, 0x7FF, 0x7FF, 0x7FF, 0x7FF]
    assert listener.got[1][0] == FRAME_NS  # it waited for the frame on the wire, no more
    assert hub.report()["senders"]["flood"]["refused"] == 1
    report = hub.report()
    assert report["senders"]["controller"]["max_wait_us"] == pytest.approx(
        (FRAME_NS - FRAME_NS // 3) / 1e3, abs=0.1
    )


def test_a_flood_of_id_0_starves_everyone_else(bus: Bus) -> None:
    hub, clock, controller, flood, listener = bus
    assert hub.send(frame(0x101), controller)  # on the wire before the flood
    for _ in range(4):
        hub.send(frame(0x000), flood)
    hub.send(frame(0x101), controller)
    for step in range(1, 50):  # the flood keeps its queue full
        clock.ns = step * FRAME_NS
        while hub.send(frame(0x000), flood):
            pass
        hub.advance()
    assert [arb for _, arb in listener.got].count(0x101) == 1  # the second never got the wire
    assert all(arb == 0 for _, arb in listener.got[1:])
    assert hub.report()["senders"]["flood"]["share"] > 0.95


def test_the_wire_carries_no_more_than_its_bitrate(bus: Bus) -> None:
    hub, clock, _, flood, listener = bus
    sent = 0
    for step in range(1000):
        clock.ns = step * 10_000  # 10 us apart: far more than the wire carries
        sent += hub.send(frame(0x7FF), flood)
        hub.advance()
    assert len(listener.got) <= clock.ns // FRAME_NS + 1
    assert len(listener.got) >= clock.ns // FRAME_NS - 1
    assert hub.report()["senders"]["flood"]["refused"] == 1000 - sent > 0


@pytest.mark.parametrize(
    ("a", "b"),
    [
        (frame(0x100), frame(0x101)),
        (frame(0x101), frame(0x101 << 18, extended=True)),  # same base id: the 11-bit frame first
        (frame(0x0FF << 18 | 0x3FFFF, extended=True), frame(0x100)),
        (frame(0x00000101, extended=True), frame(0x001)),  # a 29-bit 0x101 is base id 0x000
    ],
)
def test_arbitration_lets_the_lower_id_win(a: can.Message, b: can.Message) -> None:
    assert arbitration_key(a) < arbitration_key(b)


def _in_process_run(bitrate: int) -> tuple[dict[str, float], str | None, int]:
    """A lockstep second on the in-process bus at ``bitrate``: its wire's report, how the
    run ended, and the frames the controller gave up."""
    import drive

    bus = can.Bus(interface="emulator", bitrate=bitrate)
    error = None
    try:
        with drive.Loop(bus, {}) as loop:
            try:
                loop.run(seconds=1.0)
            except drive.DriveError as exc:
                error = str(exc)
        summary = loop.summary()
        return bus.wire.report(), summary.stop_reason or error, summary.send_failures
    finally:
        bus.shutdown()


def test_the_in_process_bus_carries_the_loop_at_its_bitrate_and_accounts_its_wire() -> None:
    fast, ended, failures = _in_process_run(1_000_000)
    half, _, _ = _in_process_run(500_000)
    assert ended == "duration reached" and failures == 0
    assert fast["refused"] == 0 and half["refused"] == 0 and fast["frames"] == half["frames"] > 2000
    # the same frames take twice the wire at half the rate (to the last frame's end), and a
    # third of it at 1 Mbit/s: a command and a feedback a millisecond, status and telemetry
    assert half["load"] == pytest.approx(2 * fast["load"], rel=3e-3)
    assert 0.25 < fast["load"] < 0.4
    assert fast["max_wait_us"] < half["max_wait_us"] < 2e3  # a burst at the start, no backlog


def test_a_loop_the_in_process_bus_cannot_carry_is_refused_as_a_full_transmit_queue() -> None:
    # 260 % of 125 kbit/s: the controller's queue fills and its frames are refused (ENOBUFS),
    # which a run on a real bus that slow meets too; the same refusals every time (lockstep)
    report, ended, failures = _in_process_run(125_000)
    assert report["refused"] > 0 and failures > 0
    assert ended is not None and "Transmit buffer full" in ended and "125 kbit/s bus (ENOBUFS)" in ended
    assert report["load"] == pytest.approx(1.0, abs=0.01)  # the wire was never idle
    assert _in_process_run(125_000)[0] == report


def test_fd_frames_hold_the_wire_for_both_phases_and_only_an_fd_bus_takes_them() -> None:
    """A CAN FD frame on the in-process wire: its arbitration phase at the nominal rate, its
    data phase at the data rate where BRS is set (at the nominal rate where it is not), the
    data padded to a DLC's length; a classic bus refuses FD frames in one line."""
    from emulator.bus.wire import LockstepWire

    wire = LockstepWire(1_000_000, 1e-3, 5_000_000)
    fd = {
        brs: can.Message(
            arbitration_id=0x300, is_extended_id=False, is_fd=True, bitrate_switch=brs, data=bytes(64)
        )
        for brs in (True, False)
    }
    nominal, data = fd_bits(64)
    assert wire.frame_time(fd[True]) == pytest.approx(nominal / 1e6 + data / 5e6)
    assert wire.frame_time(fd[False]) == pytest.approx((nominal + data) / 1e6)
    assert 150e-6 < wire.frame_time(fd[True]) < 200e-6  # a 64-byte frame at 1 and 5 Mbit/s
    odd = can.Message(arbitration_id=0x300, is_extended_id=False, is_fd=True, data=bytes(9))
    twelve = can.Message(arbitration_id=0x300, is_extended_id=False, is_fd=True, data=bytes(12))
    assert wire.frame_time(odd) == wire.frame_time(twelve)  # 9 bytes go as a 12-byte frame
    for _ in range(3):  # back to back within one sample: each waits for the ones before
        assert wire.carry(fd[True], 0, queue=64)
    assert wire.max_wait == pytest.approx(2 * wire.frame_time(fd[True]))
    assert wire.report()["data_bitrate"] == 5e6
    classic = can.Bus(interface="emulator")
    try:
        with pytest.raises(can.CanOperationError, match=r"CAN FD frame \(0x300, 64 bytes\).*fd=True"):
            classic.send(fd[True])
        with pytest.raises(can.CanOperationError, match=r"9 bytes .*at most 8"):
            classic.send(can.Message(arbitration_id=0x300, is_extended_id=False, data=bytes(9)))
    finally:
        classic.shutdown()
    flexible = can.Bus(interface="emulator", fd=True, data_bitrate=5_000_000)
    try:
        flexible.send(fd[True])  # taken: no drive reads 0x300
        assert flexible.wire.report()["frames"] == 1
    finally:
        flexible.shutdown()


def test_a_member_that_leaves_with_frames_queued_still_sends_them_and_hears_no_more(bus: Bus) -> None:
    """As a CAN controller sends what was written to it: a client that writes a frame and
    closes at once (its frame queued behind a busy wire) still puts it on the bus."""
    hub, clock, controller, flood, listener = bus
    assert hub.send(frame(0x101), controller)  # the wire is busy with it
    assert hub.send(frame(0x7F0), flood) and hub.send(frame(0x7F1), flood)
    hub.leave(flood)
    assert hub.send(frame(0x102), controller)
    pump(hub, clock, 10 * FRAME_NS)
    assert [arb for _, arb in listener.got] == [0x101, 0x102, 0x7F0, 0x7F1]
    assert flood.got == [(0, 0x101)]  # what came before it left; nothing after
    report = hub.report()["senders"]
    assert report["flood"]["frames"] == 2 and report["controller"]["frames"] == 2
    assert hub.due_in() is None  # nothing of it is left waiting
