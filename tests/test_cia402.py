"""CiA 402 cyclic synchronous torque: tables, golden bytes, end to end against the emulator."""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import can
import cantools
import pytest

from drive.protocol.cia402 import CIA402_DBC, STATUSWORD, CiA402Profile, command_of, state_of
from drive.protocol.profile import Position, State
from emulator.node import DriveNode
from emulator.settings import EmulatorSettings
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
    }
    p = CiA402Profile(NODE, RATED, 16)
    assert (p.db.ids["TPDO1"], p.db.ids["RPDO1"]) == (0x185, 0x205)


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
    assert command_of(0x06, 0) == "shutdown"
    assert command_of(0x07, 0x06) == "switch_on"
    assert command_of(0x0F, 0x07) == "enable_operation"
    assert command_of(0x00, 0x0F) == "disable_voltage"
    assert command_of(0x02, 0x0F) == "quick_stop"
    assert command_of(0x80, 0x00) == "fault_reset"
    assert command_of(0x80, 0x80) == "disable_voltage"  # no rising edge, no reset


def test_golden_bytes_and_events() -> None:
    p = CiA402Profile(NODE, RATED, 16)
    assert p.command(1.23) == [(0x205, struct.pack("<HhB", 0x0F, 123, 10)), (0x80, b"")]
    assert p.startup()[0] == (0x000, bytes([1, NODE]))  # NMT start node
    tpdo = can.Message(
        arbitration_id=0x185, data=struct.pack("<Hih", 0x0027, -4096, 250), is_extended_id=False
    )
    event = p.handle(tpdo)
    assert isinstance(event, Position)
    assert event.value == pytest.approx(-4096 * 2 * 3.141592653589793 / 65536)
    assert event.state == State("Enabled", applied_torque=pytest.approx(2.5))
    assert p.quantize(1.234567) == pytest.approx(1.23)
    with pytest.raises(Exception, match="cannot hold the torque limit 500 N m"):
        p.check_torque_limit(500.0)


def run(make_bus: Callable[[str], can.BusABC], channel: str, start_in_fault: bool = False) -> dict[str, Any]:
    def prepare(nodes: list[DriveNode]) -> None:
        if start_in_fault:
            nodes[0].side.state = "FAULT"  # type: ignore[attr-defined]

    summary, (node,) = run_against_nodes(
        make_bus,
        channel,
        [EmulatorSettings(mode="lockstep", profile="cia402", node_id=NODE, rated_torque=RATED)],
        {
            "profile": "cia402",
            "node_id": NODE,
            "rated_torque": RATED,
            "duration_s": 1.0,
            "controller": {"k1": 3.0},
        },
        prepare,
    )
    summary["drive_state"] = node.side.state  # type: ignore[attr-defined]
    return summary


def rpdo_controlwords(frames: list[can.Message]) -> list[int]:
    return [struct.unpack_from("<H", m.data)[0] for m in frames if m.arbitration_id == 0x205]


def test_end_to_end_in_lockstep(virtual_buses: Callable[[str], can.BusABC]) -> None:
    sniffer = virtual_buses("cia-e2e")
    summary = run(virtual_buses, "cia-e2e")
    assert summary["error"] is None
    assert summary["ticks"] == 1000
    assert summary["saturation_reports"] == 0
    assert summary["drive_state"] == "READY_TO_SWITCH_ON"
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    words = rpdo_controlwords(frames)
    assert words[:3] == [0x06, 0x07, 0x0F]  # shutdown, switch on, enable operation
    assert words[-1] == 0x06  # back to ready to switch on
    last_torque = [struct.unpack_from("<h", m.data, 2)[0] for m in frames if m.arbitration_id == 0x205][-2]
    assert last_torque == 0
    syncs = sum(1 for m in frames if m.arbitration_id == 0x80)
    tpdos = [m for m in frames if m.arbitration_id == 0x185]
    assert len(tpdos) == syncs  # one TPDO1 per SYNC: the drive is clocked by the controller
    assert struct.unpack_from("<H", tpdos[-1].data)[0] == STATUSWORD["READY_TO_SWITCH_ON"]


def test_fault_reset_at_start_up(virtual_buses: Callable[[str], can.BusABC]) -> None:
    sniffer = virtual_buses("cia-fault")
    summary = run(virtual_buses, "cia-fault", start_in_fault=True)
    assert summary["error"] is None
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    assert rpdo_controlwords(frames)[:4] == [0x06, 0x80, 0x06, 0x07]  # reset, then the usual walk
