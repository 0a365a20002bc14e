"""CiA 402 cyclic synchronous torque: tables, golden bytes against python-canopen, the SDO
start-up from a drive's factory state, its quirks, and end to end against the emulator."""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import canopen
import cantools
import pytest

from drive.core.controller import AdaptiveController
from drive.errors import ConfigError
from drive.protocol.profile import Position, State
from drive.protocol.profiles import cia402 as p
from drive.protocol.profiles.cia402 import CIA402_DBC, STATUSWORD, CiA402Profile, command_of, state_of
from drive.protocol.states import DriveState
from drive.runtime.axis import Axis
from drive.runtime.supervisor import DRIFT_WINDOW
from drive.settings.controller import load_settings
from drive.settings.emulator import CiA402Quirks, EmulatorSettings, MeasuredTorque
from drive.settings.faults import FaultSettings
from emulator.drives.node import DriveNode
from tests.conftest import run_against_nodes

NODE = 5
RATED = 10.0


def test_dbc_loads_strictly_and_ids_follow_the_node() -> None:
    db = cantools.database.load_file(str(CIA402_DBC), strict=True)
    assert {m.name: m.frame_id for m in db.messages} == {
        "NMT": 0,
        "SYNC": 0x80,
        "TPDO1": 0x181,
        "RPDO1": 0x201,
        "Heartbeat": 0x701,
        "EMCY": 0x81,
        "MasterHeartbeat": 0x77F,
    }
    ids = CiA402Profile(NODE, RATED, 16).db.ids
    assert (ids["TPDO1"], ids["RPDO1"], ids["Heartbeat"], ids["SYNC"]) == (0x185, 0x205, 0x705, 0x80)
    assert (ids["EMCY"], ids["MasterHeartbeat"]) == (0x85, 0x77F)
    assert CiA402Profile(NODE, RATED, 16, master_id=1).db.ids["MasterHeartbeat"] == 0x701


@pytest.mark.parametrize(("message", "mapping"), [("RPDO1", p.RPDO1_MAPPING), ("TPDO1", p.TPDO1_MAPPING)])
def test_the_mapping_written_by_sdo_is_the_dbc_layout(message: str, mapping: Any) -> None:
    """The objects the set-up maps, in order and size, are the DBC's signals, bit for bit."""
    db = cantools.database.load_file(str(CIA402_DBC), strict=True)
    signals = sorted(db.get_message_by_name(message).signals, key=lambda s: s.start)
    offset = 0
    for signal, (_, _, bits) in zip(signals, mapping, strict=True):
        assert (signal.start, signal.length) == (offset, bits)
        offset += bits
    assert db.get_message_by_name(message).length == offset // 8


def test_pdo_bytes_equal_python_canopen_pdomap() -> None:
    """RPDO1 as the profile sends it and TPDO1 as it reads it are the bytes python-canopen's
    PdoMap makes from the EDS with the loop's mapping."""
    node = canopen.LocalNode(NODE, str(p.CIA402_EDS))
    rpdo, tpdo = node.rpdo[1], node.tpdo[1]
    for pdo, mapping in ((rpdo, p.RPDO1_MAPPING), (tpdo, p.TPDO1_MAPPING)):
        pdo.clear()
        for index, subindex, bits in mapping:
            pdo.add_variable(index, subindex, bits)
    rpdo[p.CONTROLWORD].raw = p.CiA402Command.ENABLE_OPERATION
    rpdo[p.TARGET_TORQUE].raw = -123
    rpdo[p.MODES_OF_OPERATION].raw = p.CST
    profile = CiA402Profile(NODE, RATED, 16)
    assert profile.command(-1.23) == [(0x205, bytes(rpdo.data))]
    tpdo[p.STATUSWORD_OBJECT].raw = 0x1237
    tpdo[p.POSITION_ACTUAL].raw = -4096
    tpdo[p.TORQUE_ACTUAL].raw = 250
    event = profile.handle(can.Message(arbitration_id=0x185, data=bytes(tpdo.data), is_extended_id=False))
    assert isinstance(event, Position)
    assert event.value == pytest.approx(-4096 * 2 * 3.141592653589793 / 65536)
    assert event.state == State(DriveState.ENABLED, applied_torque=pytest.approx(2.5))


@pytest.mark.parametrize(
    ("statusword", "state"),
    [
        (0x0040, "SWITCH_ON_DISABLED"),
        (0x0221, "READY_TO_SWITCH_ON"),
        (0x0233, "SWITCHED_ON"),
        (0x1237, "OPERATION_ENABLED"),
        (0x0007, "QUICK_STOP_ACTIVE"),
        (0x000F, "FAULT_REACTION_ACTIVE"),
        (0x0008, "FAULT"),
        (0x0000, "NOT_READY_TO_SWITCH_ON"),
    ],
)
def test_statusword_table(statusword: int, state: str) -> None:
    assert state_of(statusword) == state


def test_controlword_commands() -> None:
    c = p.CiA402Command
    assert command_of(0x06, 0) is c.SHUTDOWN
    assert command_of(0x07, 0x06) is c.SWITCH_ON
    assert command_of(0x0F, 0x07) is c.ENABLE_OPERATION
    assert command_of(0x00, 0x0F) is c.DISABLE_VOLTAGE
    assert command_of(0x02, 0x0F) is c.QUICK_STOP
    assert command_of(0x80, 0x00) is c.FAULT_RESET
    assert command_of(0x80, 0x80) is c.DISABLE_VOLTAGE  # no rising edge, no reset
    # each command is the controlword that gives it, from any state's last word
    assert all(command_of(int(cmd), 0) is cmd for cmd in c)


@pytest.mark.parametrize(
    ("dt", "period"),
    [(1e-3, (1, -3)), (5e-4, (5, -4)), (2.5e-4, (25, -5)), (2e-3, (2, -3)), (1.25e-4, (125, -6))],
)
def test_interpolation_period_from_the_rate(dt: float, period: tuple[int, int]) -> None:
    assert p.interpolation_period(dt) == period


def test_interpolation_period_refuses_a_rate_0x60c2_cannot_say() -> None:
    with pytest.raises(ConfigError, match=r"rate_hz 3000: the period 333.333 µs is not value × 10\^index"):
        p.interpolation_period(1 / 3000)


def synced(profile: CiA402Profile, msg: can.Message) -> Any:
    """``msg`` handled as the answer to a SYNC of its own (the drive's next sample)."""
    t = profile.syncs.sent + 1.0
    profile.cycle_sent(0x80, t)
    msg.timestamp = t + 0.5
    return profile.handle(msg)


def tpdo(statusword: int, position: int = 0, torque: int = 0) -> can.Message:
    return can.Message(
        arbitration_id=0x185, data=struct.pack("<Hih", statusword, position, torque), is_extended_id=False
    )


def controlwords(frames: list[tuple[int, bytes]]) -> list[int]:
    return [struct.unpack_from("<H", data)[0] for arb, data in frames if arb == 0x205]


def test_torque_not_followed_is_a_fault_in_the_run() -> None:
    profile = CiA402Profile(NODE, RATED, 16)
    profile.startup()
    assert profile.handle(tpdo(0x0027)) == State(DriveState.DISABLED)  # start-up waits for bit 12
    assert "bit 12 clear" in profile.waiting_for
    assert isinstance(profile.handle(tpdo(0x1027)), Position)
    event = profile.handle(tpdo(0x0027))
    assert isinstance(event, State) and event.state == DriveState.FAULT
    assert "bit 12 clear: the drive does not follow the target torque" in event.fault


def test_fault_reset_retries_then_gives_up() -> None:
    """Rising edges of bit 7, each given fault_reset_s of drive time (TPDO1s), then a final fault."""
    profile = CiA402Profile(NODE, RATED, 16, rate_hz=1000.0, fault_reset_s=0.01, fault_reset_tries=3)
    assert profile.handle(tpdo(0x0208)) == State(DriveState.FAULT, "statusword 0x0208 (FAULT)")
    sent = profile.clear_fault()
    events = []
    for _ in range(40):
        events.append(profile.handle(tpdo(0x0208)))
        sent += profile.outbox()
    words = controlwords(sent)
    assert words == [0x06, 0x80, 0x06, 0x80, 0x06, 0x80]  # three edges, each from low
    first = next(i for i, e in enumerate(events) if e is not None)
    assert first == 3 * 10 + 2  # 10 samples per try, plus the two low edges between them
    assert events[first] == State(
        DriveState.FAULT, "statusword 0x0208 (FAULT): still in fault after 3 fault resets, 10 ms each"
    )
    assert events[-1] == State(DriveState.FAULT, "statusword 0x0208 (FAULT)")  # then the plain fault


def test_no_reset_while_the_fault_reaction_runs() -> None:
    profile = CiA402Profile(NODE, RATED, 16)
    sent = profile.clear_fault()
    for _ in range(5):
        assert profile.handle(tpdo(0x000F)) is None  # fault reaction active: the standard ignores a reset
        sent += profile.outbox()
    assert controlwords(sent) == [0x06]
    profile.handle(tpdo(0x0008))
    assert controlwords(profile.outbox()) == [0x80]


def test_heartbeat_consumer() -> None:
    profile = CiA402Profile(NODE, RATED, 16, rate_hz=1000.0)
    profile.monitor_heartbeat(100)
    beat = can.Message(arbitration_id=0x705, data=bytes([5]), is_extended_id=False)
    for _ in range(150):
        assert isinstance(synced(profile, tpdo(0x1237)), Position)
    assert profile.handle(beat) is None
    for _ in range(150):
        synced(profile, tpdo(0x1237))
    event = synced(profile, tpdo(0x1237))
    assert isinstance(event, State) and event.state == DriveState.FAULT
    assert event.fault.startswith("no heartbeat for 151 samples (producer time 0x1017 = 100 ms)")
    left = profile.handle(can.Message(arbitration_id=0x705, data=bytes([0x7F]), is_extended_id=False))
    assert left == State(DriveState.FAULT, "the drive left OPERATIONAL: its heartbeat says PRE-OPERATIONAL")


# --- against the emulated drive ----------------------------------------------------------------


def run(
    make_bus: Callable[[str], can.BusABC],
    channel: str,
    quirks: CiA402Quirks | None = None,
    prepare: Callable[[list[DriveNode]], None] | None = None,
    emulator: dict[str, Any] | None = None,
    **overrides: Any,
) -> tuple[dict[str, Any], DriveNode, list[can.Message]]:
    sniffer = make_bus(channel)
    emulated = EmulatorSettings(
        mode="lockstep",
        profile="cia402",
        node_id=NODE,
        rated_torque=RATED,
        cia402=quirks or CiA402Quirks(),
        **(emulator or {}),
    )
    summary, (node,) = run_against_nodes(
        make_bus,
        channel,
        [emulated],
        {"profile": "cia402", "node_id": NODE, "duration_s": 1.0, "controller": {"k1": 3.0}, **overrides},
        prepare,
    )
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    return summary, node, frames


def pdo_words(frames: list[can.Message]) -> list[int]:
    return controlwords([(m.arbitration_id, bytes(m.data)) for m in frames])


def test_from_factory_state_to_operation_enabled_by_sdo(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, node, frames = run(virtual_buses, "cia-factory")
    assert summary.error is None, summary.error
    assert summary.ticks + summary.periods_skipped == 1000  # a stall's periods skipped
    assert summary.saturation_reports == 0
    side = node.side
    od = side.node.sdo  # type: ignore[attr-defined]
    # the drive's dictionary now holds the loop's mapping, synchronous, and the timing
    for number, mapping in (
        (p.RPDO1_MAPPING_OBJECT, p.RPDO1_MAPPING),
        (p.TPDO1_MAPPING_OBJECT, p.TPDO1_MAPPING),
    ):
        entries = [od[number][k].raw for k in range(1, od[number][0].raw + 1)]
        assert entries == [i << 16 | s << 8 | b for i, s, b in mapping]
    assert od[p.RPDO1_COMMUNICATION][2].raw == od[p.TPDO1_COMMUNICATION][2].raw == p.SYNCHRONOUS
    assert (od[0x60C2][1].raw, od[0x60C2][2].raw, od[0x1006].raw) == (1, -3, 1000)
    assert od[0x1017].raw == 100
    assert side.state == "READY_TO_SWITCH_ON"  # type: ignore[attr-defined]
    # SDO before NMT start, PDOs only after it
    ids = [m.arbitration_id for m in frames]
    start = next(i for i, m in enumerate(frames) if m.arbitration_id == 0 and m.data[0] == 1)
    assert 0x605 in ids[:start] and 0x585 in ids[:start]
    assert 0x205 not in ids[:start] and 0x185 not in ids[:start]
    # the per-tick frames are unchanged: RPDO1 (5 bytes) then one SYNC; one TPDO1 per SYNC
    pdos = [m for m in frames[start:] if m.arbitration_id in (0x205, 0x80)]
    enabled = next(i for i, m in enumerate(pdos) if m.arbitration_id == 0x205 and m.data[0] == 0x0F)
    stop = next(
        i for i in range(enabled, len(pdos)) if pdos[i].arbitration_id == 0x205 and pdos[i].data[0] == 0x06
    )
    ticks = [(m.arbitration_id, len(m.data)) for m in pdos[:stop]]
    assert ticks[-5:] == [(0x205, 5), (0x80, 0), (0x205, 5), (0x80, 0), (0x80, 0)]  # the stop's SYNC last
    # the stop right after a SYNC (in the window the drive takes it in), and after each
    # SYNC until the drive said it stopped; then SYNCs alone
    stopping = [(m.arbitration_id, m.data[0] if m.data else None) for m in pdos[stop - 1 :]]
    pairs = 0
    while stopping[2 * pairs : 2 * pairs + 2] == [(0x80, None), (0x205, 0x06)]:
        pairs += 1
    assert pairs >= 1 and set(stopping[2 * pairs :]) <= {(0x80, None)}, stopping
    tpdos = [m for m in frames[start:] if m.arbitration_id == 0x185]
    syncs = [m for m in frames[start:] if m.arbitration_id == 0x80]
    assert len(tpdos) == len(syncs) and {len(m.data) for m in tpdos} == {8}
    assert any(m.arbitration_id == 0x705 and m.data[0] == 5 for m in frames)  # heartbeat, operational
    words = pdo_words(frames)
    assert words[:3] == [0x06, 0x07, 0x0F]  # shutdown, switch on, enable operation
    assert words[-1] == 0x06  # the stop: out of operation enabled, target torque zero
    assert struct.unpack_from("<h", [m for m in frames if m.arbitration_id == 0x205][-1].data, 2)[0] == 0
    assert struct.unpack_from("<H", tpdos[-1].data)[0] & 0x6F == STATUSWORD["READY_TO_SWITCH_ON"]


def test_check_only_refuses_the_factory_mapping(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, _, frames = run(virtual_buses, "cia-check", cia402={"pdo_mapping": "check"})
    assert summary.error == (
        "CiA 402 node 5: RPDO1 is 0x6040:0 (controlword, 16 bits), transmission type 255, COB-ID 0x205 "
        "enabled; the loop needs 0x6040:0 (controlword, 16 bits), 0x6071:0 (target torque, 16 bits), "
        "0x6060:0 (modes of operation, 8 bits), synchronous (transmission type 1), COB-ID 0x205: set "
        "cia402.pdo_mapping: write, or map it with the vendor's tool"
    )
    assert summary.ticks == 0
    assert p.CiA402Command.ENABLE_OPERATION not in pdo_words(frames)


def test_rated_torque_comes_from_the_drive(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, _, _ = run(virtual_buses, "cia-rated", rated_torque=20.0)
    assert summary.error == (
        "CiA 402 node 5: 0x6076 (motor rated torque) reads 10 N m, the settings say rated_torque: 20; "
        "remove rated_torque to use the drive's"
    )


def test_position_scaling_is_checked(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, _, _ = run(virtual_buses, "cia-scale", encoder_bits=17)
    assert summary.error == (
        "CiA 402 node 5: 0x608F (position encoder resolution) reads 65536 increments per 1 revolution(s), "
        "but encoder_bits: 17 means 131072: set encoder_bits: 16"
    )


def test_quirk_starts_in_fault(virtual_buses: Callable[[str], can.BusABC]) -> None:
    quirks = CiA402Quirks(start_in_fault=True)
    summary, _, frames = run(virtual_buses, "cia-fault", quirks)
    assert summary.error == (
        "the drive is in fault from before this run (statusword 0x0208 (FAULT)): clear it with "
        "'drive clear-fault --config FILE', or set clear_faults: true"
    )
    assert p.CiA402Command.ENABLE_OPERATION not in pdo_words(frames)
    summary, _, frames = run(virtual_buses, "cia-fault-cleared", quirks, clear_faults=True)
    assert summary.error is None, summary.error
    words = pdo_words(frames)
    reset = words.index(0x80)
    assert words[reset - 1] == 0x06 and words[reset + 1 :][:3] == [0x06, 0x07, 0x0F]


def test_quirk_statusword_lags_two_syncs(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """A lagging statusword is no fault: the reset waits for it, the walk repeats a step."""
    quirks = CiA402Quirks(start_in_fault=True, statusword_lag=2)
    summary, _, frames = run(virtual_buses, "cia-lag", quirks, clear_faults=True)
    assert summary.error is None, summary.error
    assert summary.ticks + summary.periods_skipped == 1000  # a stall's periods skipped
    assert pdo_words(frames).count(0x80) == 1  # one reset was enough, though the statusword lagged


def test_quirk_refuses_mode_10(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, _, frames = run(virtual_buses, "cia-mode", CiA402Quirks(refuse_cst=True))
    assert summary.error == (
        "CiA 402 node 5: it does not take cyclic synchronous torque: 0x6061 (modes of operation display) "
        "reads 0 after 0x6060 = 10; 0x6502 (supported drive modes) reads 0x00000180, bit 9 (CST) clear"
    )
    assert p.CiA402Command.ENABLE_OPERATION not in pdo_words(frames)


def test_a_silent_bus_names_the_node(virtual_buses: Callable[[str], can.BusABC]) -> None:
    summary, _, _ = run(virtual_buses, "cia-absent", node_id=6, cia402={"sdo_timeout_s": 0.05})
    assert summary.error == (
        "CiA 402 node 6: reading 0x1000: no SDO answer (No SDO response received); is the drive on the bus, "
        "at this node id and bit rate?"
    )


NMT_PRE_OPERATIONAL = can.Message(arbitration_id=0, data=bytes([0x80, NODE]), is_extended_id=False)


def at_sample(node: DriveNode, sample: int, syncs: dict[str, int], action: Callable[[], Any]) -> None:
    """``action`` once, after the emulated drive's plant step of ``sample`` (its
    ``on_sample`` seam); the SYNCs it had counted then go in ``syncs["at_nmt"]``."""

    def once(n: DriveNode) -> None:
        if n.sample == sample and not syncs:
            syncs["at_nmt"] = n.side._syncs  # type: ignore[attr-defined]
            action()

    node.on_sample = once


def test_drive_leaving_operational_stops_the_run(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """A master the controller cannot hear (behind a gateway, say) sends the drive to
    pre-operational mid-run: its heartbeat says so."""

    syncs = {}

    def prepare(nodes: list[DriveNode]) -> None:
        node = nodes[0]
        at_sample(node, 300, syncs, lambda: node.handle(NMT_PRE_OPERATIONAL))

    summary, _, _ = run(virtual_buses, "cia-nmt", prepare=prepare, clock="local", feedback_timeout_ticks=1000)
    assert summary.error == (
        "the drive reports a fault: the drive left OPERATIONAL: its heartbeat says PRE-OPERATIONAL"
    )
    # within one heartbeat period (100 SYNCs: one a tick) of the SYNC the NMT came after,
    # counted in SYNCs, since under load a tick may pass without the drive stepping (and
    # the drive steps at most once a tick: sample 300 is at tick 300 or later)
    assert 300 <= summary.ticks <= syncs["at_nmt"] + 100 + 5


def test_another_masters_nmt_stops_the_run_at_once(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """NMT is the controller's id: a second master's command on it is another sender."""
    intruder = virtual_buses("cia-nmt-foreign")
    syncs = {}

    def prepare(nodes: list[DriveNode]) -> None:
        at_sample(nodes[0], 300, syncs, lambda: intruder.send(NMT_PRE_OPERATIONAL))

    summary, _, _ = run(
        virtual_buses, "cia-nmt-foreign", prepare=prepare, clock="local", feedback_timeout_ticks=1000
    )
    assert summary.error.startswith("NMT (0x000) came from the bus, and this controller sends that id")
    assert "another sender" in summary.error
    # at the frame, not a heartbeat period (100) later; counted in SYNCs (one a tick), since
    # under load a tick may pass without the drive stepping
    # (the drive steps at most once a tick: sample 300 is at tick 300 or later)
    assert 300 <= summary.ticks < syncs["at_nmt"] + 50


def test_two_axes_share_one_sync_per_tick(virtual_buses: Callable[[str], can.BusABC]) -> None:
    sniffer = virtual_buses("cia-two")
    drives = [
        EmulatorSettings(mode="lockstep", profile="cia402", node_id=n, rated_torque=RATED) for n in (1, 2)
    ]
    axes = [{"node_id": n, "controller": {"k1": 3.0}} for n in (1, 2)]
    summary, nodes = run_against_nodes(
        virtual_buses, "cia-two", drives, {"profile": "cia402", "duration_s": 0.5, "axes": axes}
    )
    assert summary.error is None, summary.error
    assert summary.ticks + summary.periods_skipped == 500  # a stall's periods skipped
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    start = max(i for i, m in enumerate(frames) if m.arbitration_id == 0 and m.data[0] == 1)
    syncs = sum(m.arbitration_id == 0x80 for m in frames[start:])
    assert summary.ticks <= syncs < 1.2 * summary.ticks  # one per tick (and a few to start, stop)
    for node in (1, 2):
        # one TPDO1 per SYNC, up to the drive's last (a SYNC the stop sends as the drives stop
        # may go unanswered)
        tpdos = [i for i, m in enumerate(frames) if i >= start and m.arbitration_id == 0x180 + node]
        answered = sum(m.arbitration_id == 0x80 for m in frames[start : tpdos[-1]])
        assert len(tpdos) == answered >= summary.ticks
    # both drives ran on the same SYNCs, as many samples each as the bus had SYNCs with both
    # enabled: but the stop disables one drive, then the other, and a SYNC between the two
    # (the loop's cycle goes on while it stops) is the second's alone
    assert abs(nodes[0].sample - nodes[1].sample) <= 1 and min(nodes[0].sample, nodes[1].sample) >= 500


def eds_without(path: Path, *objects: str) -> Path:
    """The shipped EDS with ``objects`` (and their sub-entries) taken out: a drive's own EDS
    that lacks them."""
    text = p.CIA402_EDS.read_text()
    for obj in objects:
        text = re.sub(rf"\n\[{obj}(sub\d+)?\]\n(?:[^\[\n].*\n)*", "\n", text)
        text = re.sub(rf"\n\d+=0x{obj}\n", "\n", text)
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("objects", "said"),
    [
        (("6077",), "its EDS has no 0x6077 (torque actual value), which the loop's PDOs map"),
        (("1400", "1600"), "its EDS has no RPDO1 or TPDO1 (0x1400/0x1600, 0x1800/0x1A00)"),
        (("6076",), "reading 0x6076: the object is not in its EDS (cia402.eds: give the drive's own)"),
        (("60C2",), "its EDS has no 0x60C2 (interpolation time period), which CST needs"),
    ],
)
def test_an_eds_that_lacks_what_the_loop_needs(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path, objects: tuple[str, ...], said: str
) -> None:
    eds = eds_without(tmp_path / "drive.eds", *objects)
    summary, _, frames = run(virtual_buses, f"cia-eds-{'-'.join(objects)}", cia402={"eds": str(eds)})
    assert summary.error == f"CiA 402 node 5: {said}"
    assert p.CiA402Command.ENABLE_OPERATION not in pdo_words(frames)


def test_a_lost_tpdo1_counts_two_samples_by_the_syncs_and_the_log_replays_the_run(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path
) -> None:
    """CiA 402 drive time is counted in SYNCs: with 2 % of the TPDO1s dropped, the loop
    counts each lost one (not one sample per TPDO1, nor the tick it happened to read it
    in), and the log, read with the same profile, replays the run to its final estimates."""
    from drive.settings.faults import FaultSettings
    from drive.tuning.tune import tune

    log = tmp_path / "drops.blf"
    emulated = EmulatorSettings(
        mode="lockstep",
        profile="cia402",
        node_id=NODE,
        rated_torque=RATED,
        faults=FaultSettings(seed=5, drop_rate=0.02, start_s=0.05),
    )
    summary, (node,) = run_against_nodes(
        virtual_buses,
        "cia-drops",
        [emulated],
        {
            "profile": "cia402",
            "node_id": NODE,
            "clock": "local",
            "duration_s": 2.0,
            "controller": {"k1": 3.0},
            "log": {"file": str(log)},
            "feedback_timeout_ticks": 200,  # the drive steps once a SYNC: under load, late
        },
    )
    assert summary.error is None, summary.error
    assert node.faults is not None
    dropped = node.faults.injected  # over the drive's whole run, its stop included
    # a TPDO1 the drive's thread sent after the next SYNC went out is that SYNC's, and the
    # one answering it is dropped (one a SYNC): an extra sample lost, counted as repeated
    late = summary.repeated_frames
    assert summary.invalid_frames == 0
    assert dropped > 20 and dropped - 2 <= summary.samples_lost - late <= dropped
    report = tune(log, None, None, None, None, progress=False)
    assert report["feedback_gaps"] == summary.samples_lost
    online = next(c for c in report["candidates"] if c["online"])
    assert online["final_max_rel_error"] == 0.0


@pytest.mark.parametrize("noise", [0.0, 0.003, 0.03])
def test_a_torque_actual_measured_from_the_currents_runs_a_whole_run(
    virtual_buses: Callable[[str], can.BusABC], noise: float
) -> None:
    """0x6077 as drives compute it, from the measured currents: a current loop's lag and
    noise of ``noise`` rated torques (1 sigma; AMK says 0x6077 may differ by 3 %).  The
    supervision took it for another sender after 3 ticks at 0.3 % while it asked for an
    exact echo (its band 0, as below)."""
    measured = MeasuredTorque(noise=noise, seed=11)
    summary, _, _ = run(
        virtual_buses, f"cia-noise-{noise}", emulator={"measured_torque": measured}, duration_s=5.0
    )
    assert summary.error is None, summary.error
    assert summary.ticks + summary.periods_skipped == 5000 and summary.saturation_reports == 0
    if noise:
        exact, _, _ = run(
            virtual_buses,
            f"cia-noise-exact-{noise}",
            emulator={"measured_torque": measured},
            duration_s=5.0,
            cia402={"torque_actual_band": 0.0},
        )
        assert exact.error is not None and "applied torque is not ours" in exact.error
        assert exact.ticks < 50


@pytest.mark.parametrize(("foreign", "within"), [(3.0, 2), (0.8, 2 + DRIFT_WINDOW)])
def test_a_second_senders_torque_under_measurement_noise_stops_the_run(
    virtual_buses: Callable[[str], can.BusABC], foreign: float, within: int
) -> None:
    """Another sender the controller cannot see adds ``foreign`` N m from 1 s on, to a
    drive that measures with 3 % of noise: beyond twice the band (0.1 rated: 1 N m) the
    first report stops the run; below it, beyond half the band, the mean of the window."""
    summary, node, _ = run(
        virtual_buses,
        f"cia-foreign-{foreign}",
        emulator={
            "measured_torque": MeasuredTorque(noise=0.03, seed=5),
            "faults": FaultSettings(foreign_torque=foreign, start_s=1.0),
        },
        duration_s=3.0,
    )
    assert summary.error is not None and "applied torque is not ours" in summary.error, summary.error
    assert 1000 <= node.sample <= 1000 + within + 2, node.sample
    if within == 2:  # one report: it may also be a command of ours the drive took too late
        assert "behind the SYNC (0x1007)" in summary.error, summary.error


def eds_changed(path: Path, section: str, **keys: str) -> Path:
    """The shipped EDS with ``keys`` of ``[section]`` set (DefaultValue, LowLimit...)."""
    text = p.CIA402_EDS.read_text()
    head = f"[{section}]\n"
    start = text.index(head) + len(head)
    end = text.index("\n\n", start)
    lines = [line for line in text[start:end].splitlines() if line.split("=")[0] not in keys]
    lines += [f"{key}={value}" for key, value in keys.items()]
    path.write_text(text[:start] + "\n".join(lines) + text[end:])
    return path


def test_a_drive_that_faults_says_why_in_an_emcy_named_in_the_stop(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """The emulated drive sends EMCY on each fault (CANopenNode does) and code 0 on its
    reset; the controller names the newest in the stop and in the summary's notes."""
    summary, _, frames = run(
        virtual_buses,
        "cia-emcy",
        emulator={"faults": FaultSettings(drive_fault=True, start_s=0.5)},
    )
    assert summary.error == (
        "the drive reports a fault: statusword 0x0208 (FAULT); it sent EMCY 0x1000 (Generic), "
        "error register 0x01"
    )
    assert "the drive sent EMCY 0x1000 (Generic), error register 0x01" in summary.notes
    emcy = [m for m in frames if m.arbitration_id == 0x80 + NODE]
    assert [bytes(m.data[:3]) for m in emcy] == [b"\x00\x10\x01"]
    # cleared on the next run: the reset's EMCY, code 0
    _, _, frames = run(virtual_buses, "cia-emcy-reset", CiA402Quirks(start_in_fault=True), clear_faults=True)
    assert [bytes(m.data[:3]) for m in frames if m.arbitration_id == 0x80 + NODE] == [b"\x00\x00\x00"]


def realtime_cia402(
    make_bus: Callable[[str], can.BusABC],
    channel: str,
    drop: Callable[[DriveNode, can.Message], bool],
    sync_watch_periods: float,
) -> tuple[Any, DriveNode]:
    """A real-time run of 1.5 s, the emulated drive watching its bus by its own clock;
    ``drop``: which frames never reach it (from the drive's own samples on)."""

    class Gateway(can.BusABC):
        def __init__(self, node: DriveNode) -> None:
            self.inner, self.node = node.bus, node
            super().__init__(channel="gateway")
            node.bus = self

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            self.inner.send(msg, timeout)

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            msg = self.inner.recv(timeout)
            return (None if msg is not None and drop(self.node, msg) else msg), False

        def shutdown(self) -> None:  # the inner bus is the fixture's to shut down
            super().shutdown()

    gateways: list[Gateway] = []
    summary, (node,) = run_against_nodes(
        make_bus,
        channel,
        [
            EmulatorSettings(
                mode="realtime",
                profile="cia402",
                node_id=NODE,
                rated_torque=RATED,
                # a watch of the SYNC by 1.5 periods trips on a stall of this shared host
                cia402=CiA402Quirks(sync_watch_periods=sync_watch_periods),
                # and so does its RPDO timeout: a stall of this process queues SYNCs the
                # loop saw no TPDO1 for, and a burst of them unanswered counts 100 ms (the
                # default) at once; the watches tested here are the others
                watchdog_ms=1000.0,
            )
        ],
        {
            "profile": "cia402",
            "node_id": NODE,
            "clock": "local",
            "duration_s": 1.5,
            "feedback_wait_s": None,
            "feedback_timeout_ticks": 500,  # a stall of this shared host is not what is tested
            "controller": {"k1": 3.0},
        },
        prepare=lambda nodes: gateways.append(Gateway(nodes[0])),
    )
    for gateway in gateways:
        gateway.shutdown()
    return summary, node


def test_the_drive_watches_the_controllers_heartbeat_and_faults_when_it_stops(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """The set-up writes the drive's consumer 0x1016 (the controller's node 127, 150 ms)
    and the controller beats every 50 ms: a drive whose controller hung faults (EMCY
    0x8130) instead of holding its torque.  Here its heartbeat stops reaching the drive."""
    beat = 0x700 + 127

    def after_half_a_second(node: DriveNode, msg: can.Message) -> bool:
        return msg.arbitration_id == beat and node.sample > 500

    summary, node = realtime_cia402(virtual_buses, "cia-consumer", after_half_a_second, 1000.0)
    consumer = node.side.node.sdo[0x1016][1].raw  # type: ignore[attr-defined]
    assert consumer == 127 << 16 | 150
    assert node.fault == "HeartbeatLost", (summary.error, node.sample)
    assert summary.error is not None and "it sent EMCY 0x8130 (HeartbeatOrLifeGuard)" in summary.error
    assert 600 <= node.sample <= 760  # 150 ms after the last beat it had (one of the last 50 samples)


def test_the_drive_faults_when_the_sync_stops(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """Periods of 0x1006 with no SYNC (100 here: a stall of this host is not it), in
    operation enabled: EMCY 0x8100 and a fault; the controller, whose TPDO1s stopped with
    the SYNC, has the EMCY in its notes."""

    def after_half_a_second(node: DriveNode, msg: can.Message) -> bool:
        return msg.arbitration_id == 0x80 and node.sample > 500

    summary, node = realtime_cia402(virtual_buses, "cia-sync-lost", after_half_a_second, 100.0)
    assert node.fault == "SyncLost" and node.sample > 500, (summary.error, node.sample)
    assert summary.error is not None
    assert any("EMCY 0x8100 (Communication)" in note for note in summary.notes), summary.notes


def test_the_mode_switch_waits_as_the_peers_do(virtual_buses: Callable[[str], can.BusABC]) -> None:
    """A drive whose 0x6061 shows mode 10 only 100 ms after 0x6060 asked (ten reads in a
    row used to give up within a few ms): polled every 20 ms for cia402.mode_switch_s."""
    slow = CiA402Quirks(mode_switch_ms=100.0)
    summary, _, _ = run(virtual_buses, "cia-slow-mode", slow)
    assert summary.error is None, summary.error
    summary, _, _ = run(virtual_buses, "cia-slow-mode-short", slow, cia402={"mode_switch_s": 0.05})
    assert summary.error is not None and "0x6061 (modes of operation display) reads 0" in summary.error


def test_a_target_clipped_at_0x6072_is_saturation_not_a_fault(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path
) -> None:
    """0x6072 = 1.5 rated torques (15 N m): the drive clips the target there and clears
    statusword bit 12 meanwhile (Synapticon's does), which stopped the run as a fault."""
    eds = str(eds_changed(tmp_path / "clip.eds", "6072", DefaultValue="1500"))
    summary, _, _ = run(virtual_buses, "cia-clip", CiA402Quirks(eds=eds), cia402={"eds": eds})
    assert summary.error is None, summary.error
    assert summary.saturation_reports > 0
    assert any(n.startswith("the drive clipped the target torque at 0x6072 (15 N m)") for n in summary.notes)


@pytest.mark.parametrize(
    ("section", "keys", "rate", "said"),
    [
        (
            "6091sub1",
            {"DefaultValue": "3"},
            1000,
            "0x6091 (gear ratio) reads 3:1 motor to shaft revolutions; the loop counts 0x6064 in "
            "encoder increments of the motor: set it to 1:1",
        ),
        (
            "60C2sub2",
            {"LowLimit": "-3", "HighLimit": "-3"},
            2000,
            "rate_hz 2000: the period 500 µs is not value × 10^index with value 1 to 255 and the "
            "index from -3 to -3, as its EDS allows, as 0x60C2 (interpolation time period) needs; "
            "choose a rate such as 1000, 2000 or 4000 that it can say",
        ),
    ],
)
def test_what_the_eds_says_of_scaling_and_timing_is_held_to(
    virtual_buses: Callable[[str], can.BusABC],
    tmp_path: Path,
    section: str,
    keys: dict[str, str],
    rate: int,
    said: str,
) -> None:
    eds = str(eds_changed(tmp_path / "drive.eds", section, **keys))
    summary, _, _ = run(
        virtual_buses, f"cia-{section}", CiA402Quirks(eds=eds), cia402={"eds": eds}, rate_hz=rate
    )
    assert summary.error == f"CiA 402 node 5: {said}"


def test_the_rpdos_answer_each_sync_within_the_drives_sync_window(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """The set-up writes the sync window 0x1007 (0.8 of the period); on its own clock the
    loop opens each period with the SYNC and answers within it, as a CANopen master does.
    The emulated drive drops an RPDO that comes after the window: the loop used to send its
    RPDO just before the next SYNC, a period after the last, so every one came too late."""
    summary, node = realtime_cia402(virtual_buses, "cia-window", lambda node, msg: False, 1000.0)
    assert summary.error is None, summary.error
    side: Any = node.side
    assert side.node.sdo[p.SYNC_WINDOW].raw == 800  # µs, at 1 kHz
    # a stall of this shared host makes a late one now and then (5 % beside three CPU
    # hogs on two cores); before, all were
    assert side.late_rpdos <= 0.25 * summary.ticks, (side.late_rpdos, summary.ticks)


def test_the_sync_window_is_counted_by_the_frames_receive_stamps(
    virtual_buses: Callable[[str], can.BusABC],
) -> None:
    """A drive's CAN controller stamps a frame on receipt: the window 0x1007 is counted
    from the SYNC's arrival to the RPDO's, not to when this process got round to it.  From
    sample 300, each RPDO1 is stamped 0.9 ms after its SYNC (the window is 0.8 ms) while
    it is handled at once: the drive drops them; counted by the time it handled them, it
    took them."""
    stamps: dict[str, float] = {}

    def late_by_its_stamp(node: DriveNode, msg: can.Message) -> bool:
        if msg.arbitration_id == 0x80:
            stamps["sync"] = msg.timestamp
        elif msg.arbitration_id == 0x200 + NODE and node.sample > 300 and "sync" in stamps:
            msg.timestamp = stamps["sync"] + 0.0009
        return False

    summary, node = realtime_cia402(virtual_buses, "cia-stamps", late_by_its_stamp, 1000.0)
    side: Any = node.side
    assert side.late_rpdos > 100, (side.late_rpdos, node.sample, summary.error)


def eds_adding(path: Path, index: int, text: str) -> Path:
    """The shipped EDS with object ``index`` added, its sections ``text``."""
    eds = p.CIA402_EDS.read_text()
    count = int(re.search(r"\[OptionalObjects\]\nSupportedObjects=(\d+)", eds).group(1))  # type: ignore[union-attr]
    eds = eds.replace(
        f"[OptionalObjects]\nSupportedObjects={count}\n",
        f"[OptionalObjects]\nSupportedObjects={count + 1}\n{count + 1}=0x{index:04X}\n",
    )
    path.write_text(eds.replace("[6502]\n", text.strip() + "\n\n[6502]\n"))
    return path


LIMITS = """
[607D]
ParameterName=Software position limit
ObjectType=0x8
SubNumber=3

[607Dsub0]
ParameterName=Highest sub-index supported
ObjectType=0x7
DataType=0x0005
AccessType=const
DefaultValue=2
PDOMapping=0

[607Dsub1]
ParameterName=Min position limit
ObjectType=0x7
DataType=0x0004
AccessType=rw
DefaultValue=-65536
PDOMapping=0

[607Dsub2]
ParameterName=Max position limit
ObjectType=0x7
DataType=0x0004
AccessType=rw
DefaultValue=65536
PDOMapping=0
"""


def test_a_software_position_limit_must_hold_the_envelopes_window(
    virtual_buses: Callable[[str], can.BusABC], tmp_path: Path
) -> None:
    """0x607D [-65536, 65536] increments is +-2 pi rad at 16 bits: the drive quick-stops
    beyond it in torque mode too, with no reason on the bus; the set-up names it."""
    eds = str(eds_adding(tmp_path / "limits.eds", 0x607D, LIMITS))
    summary, _, _ = run(virtual_buses, "cia-limit", CiA402Quirks(eds=eds), cia402={"eds": eds})
    assert summary.error == (
        "CiA 402 node 5: 0x607D (software position limit) is [-65536, 65536] increments ([-6.28319, "
        "6.28319] rad), beyond which the drive quick-stops, in torque mode too: set "
        "controller.envelope.window within it (none is set)"
    )
    inside = {"controller": {"k1": 3.0, "envelope": {"window": [-6.0, 6.0]}}}
    summary, _, _ = run(virtual_buses, "cia-limit-in", CiA402Quirks(eds=eds), cia402={"eds": eds}, **inside)
    assert summary.error is None, summary.error


def test_0x607e_is_named_for_a_wrong_direction_where_the_eds_says_it_covers_the_torque(
    tmp_path: Path,
) -> None:
    """Mitsubishi MR-J5 and SMC LECSN-T: 0x607E bit 5 is the torque polarity; the generic
    drive's EDS says nothing of it, and there 0x607E is no fix (csp/csv only)."""
    from types import SimpleNamespace

    from drive.base.timesource import SYSTEM
    from drive.runtime.canopen_setup import _Node
    from drive.settings.controller import load_settings

    polarity = """
[607E]
ParameterName=Polarity
ObjectType=0x7
DataType=0x0005
AccessType=rw
DefaultValue=0
PDOMapping=0
Description=bit 5: torque polarity
"""
    settings = load_settings(None, {"profile": "cia402", "node_id": NODE})
    for eds, said in (
        (
            eds_adding(tmp_path / "polarity.eds", 0x607E, polarity),
            "0x607E (polarity): its EDS says 'Polarity bit 5: torque polarity'",
        ),
        (p.CIA402_EDS, "0x607E covers csp/csv only"),
    ):
        profile = CiA402Profile(NODE, RATED, 16)
        drive = SimpleNamespace(object_dictionary=canopen.import_od(str(eds), NODE))
        _Node(drive, profile, settings, SYSTEM).read_limits()
        assert said in profile.direction_fix


def test_the_warning_bit_is_counted_and_said() -> None:
    profile = CiA402Profile(NODE, RATED, 16)
    profile.syncs.synced(0.0)
    tpdo = can.Message(
        arbitration_id=0x185, data=struct.pack("<HiH", 0x1237 | 0x0080, 0, 0), is_extended_id=False
    )
    tpdo.timestamp = 0.0005
    event = profile.handle(tpdo)
    assert isinstance(event, Position) and event.state == State("Enabled", applied_torque=0.0)
    assert profile.notes() == ["the drive set its warning bit (statusword bit 7) in 1 TPDO1s"]


def test_the_start_ups_zero_explains_a_report_before_the_first_commands_are_in_flight() -> None:
    """A TPDO1 reports the command taken at the SYNC before, or the one before it: after
    the first command, that is the zero the drive held from its start-up.  A report of zero
    then is not another sender's torque (it stopped a run on a loaded host at its first tick,
    "the drive applied -0.07 N m for a command of 89.77")."""
    settings = load_settings(None, {"controller": {"k1": 3.0}})
    profile = CiA402Profile(NODE, RATED, 16)
    ctrl = AdaptiveController(settings.controller_config(profile.quantum), settings.make_reference())
    axis = Axis(profile, ctrl)
    axis.observe(Position(0.1), 0)
    axis.answer()
    axis.keep()  # the first command: far from zero
    tol = 1e-3
    assert abs(ctrl.torque) > 1.0
    among = profile.reports_among
    # the start-up's zero explains a report of zero before the first commands are all in flight
    assert axis.nearest_command(0.0, tol, among) == 0.0
    assert axis.nearest_command(0.02, tol, among) == ctrl.torque  # not zero: of the command
    for _ in range(among):
        axis.keep()
    assert axis.nearest_command(0.0, tol, among) == ctrl.torque  # the zero is no longer in flight


def test_a_report_after_late_ticks_may_be_of_the_last_command_that_came_in_time() -> None:
    """A drive that drops RPDOs after its window holds the last it took: after five late
    ticks, a report of that command is ours (it stopped runs as "applied torque is not
    ours" on a loaded host), and once a tick surely came in time, it no longer is."""
    settings = load_settings(None, {"controller": {"k1": 3.0}})
    profile = CiA402Profile(NODE, RATED, 16)
    ctrl = AdaptiveController(settings.controller_config(profile.quantum), settings.make_reference())
    axis = Axis(profile, ctrl)
    among, tol = profile.reports_among, 1e-6
    torques = [0.5, 0.4, 0.3, 0.2, 0.1, 0.05]
    for torque in torques:  # the first in time, the five after it late
        axis.recent.append(torque)
        axis.since_in_window = 0 if torque == 0.5 else axis.since_in_window + 1
    assert axis.nearest_command(0.5, tol, among) == 0.5
    axis.since_in_window = 0  # then one surely in time: the drive holds that one
    assert axis.nearest_command(0.5, tol, among) == 0.2  # the nearest of the last three: not 0.5


def test_after_more_late_ticks_than_it_remembers_a_report_is_not_judged() -> None:
    """Late ticks for longer than the axis remembers commands: the drive may hold one it
    forgot, so a report matching none is judged by none (it stopped a run on a loaded host
    as "applied torque is not ours", taking the start-up's zero for the command held), and
    one matching a remembered command still is."""
    settings = load_settings(None, {"controller": {"k1": 3.0}})
    profile = CiA402Profile(NODE, RATED, 16)
    ctrl = AdaptiveController(settings.controller_config(profile.quantum), settings.make_reference())
    axis = Axis(profile, ctrl, in_flight=4)
    axis.observe(Position(0.1), 0)
    axis.answer()
    among, tol, band = profile.reports_among, 1e-6, 1.0
    for _ in range(6):  # six commands, the last five late: the first one is forgotten
        axis.keep()
        axis.since_in_window += 1
    held = ctrl.torque
    assert axis.kept == 6 and len(axis.recent) == 4
    assert axis.nearest_command(held + 0.9, tol, among, band) is None  # not the start-up's zero
    assert axis.nearest_command(held, tol, among, band) == held
    axis.since_in_window = 0  # one surely in time: the nearest of the last three again
    assert axis.nearest_command(held + 0.9, tol, among, band) == held


def test_late_from_the_start_the_zero_held_is_taken_only_where_it_is_the_nearest() -> None:
    """No command surely in time since the start: the drive may still hold its start-up's
    zero, or any command since; a report is of the nearest of them (a report of 1.95 N m
    near a command of 2.0 was judged against the zero, and stopped a loaded run)."""
    settings = load_settings(None, {"controller": {"k1": 3.0}})
    profile = CiA402Profile(NODE, RATED, 16)
    ctrl = AdaptiveController(settings.controller_config(profile.quantum), settings.make_reference())
    axis = Axis(profile, ctrl)
    among, tol, band = profile.reports_among, 1e-6, 1.0
    for torque in (2.1, 1.9, 2.2, 2.0, 1.8):
        axis.recent.append(torque)
        axis.kept += 1
        axis.since_in_window += 1
    assert axis.nearest_command(1.95, tol, among, band) == 2.0
    assert axis.nearest_command(0.3, tol, among, band) == 0.0
