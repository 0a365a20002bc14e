"""The public Python API: the loop on one's own bus as a context manager, a log as arrays."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

import drive
from drive.protocol.codec import Codec


class Boom(Exception):
    pass


def test_leaving_the_block_on_an_exception_stops_the_drive_safely(tmp_path: Path) -> None:
    bus = can.Bus(interface="emulator", plant="coulomb")
    log = tmp_path / "t.log"
    try:
        with pytest.raises(Boom), drive.Loop(bus, {"controller": {"k1": 3.0}}, log=log) as loop:
            loop.run(seconds=0.5)
            assert bus.nodes[0].state == "Enabled"
            raise Boom("the user's own code failed")
        assert bus.nodes[0].state == "Disabled" and bus.nodes[0].applied == 0.0
    finally:
        bus.shutdown()
    summary = loop.summary()
    assert summary.ticks == 500
    assert summary.error == "Boom: the user's own code failed"
    codec = Codec()
    ours = [m for m in can.LogReader(str(log)) if not m.is_rx]
    assert codec.command.decode(ours[-2].data).torque == 0.0
    assert codec.control.decode(ours[-1].data).command == "Disable"


def test_a_fault_is_raised_from_run_and_the_drive_is_stopped() -> None:
    bus = can.Bus(interface="emulator", faults={"start_s": 0.2, "drive_fault": True})
    try:
        with pytest.raises(drive.SafetyFault, match="the drive reports a fault: Injected"):  # noqa: SIM117
            with drive.Loop(bus) as loop:
                loop.run(seconds=1.0)
    finally:
        bus.shutdown()
    summary = loop.summary()
    assert summary.error == "the drive reports a fault: Injected"
    assert 200 <= summary.ticks < 1000


def test_a_run_to_its_end_reads_back_as_arrays(tmp_path: Path) -> None:
    bus = can.Bus(interface="emulator")
    log = tmp_path / "traffic.blf"
    try:
        with drive.Loop(bus, {"controller": {"k1": 7.0}}, log=log) as loop:
            loop.run(seconds=1.0)
            estimates = loop.estimates()
            with pytest.raises(RuntimeError, match="one run per loop"):
                loop.run(seconds=1.0)
    finally:
        bus.shutdown()
    summary = loop.summary()
    assert summary.stop_reason == "duration reached" and summary.error is None
    assert estimates["axis0"].theta1_hat == pytest.approx(summary.theta1_hat)
    run = drive.read_log(log)
    assert run.samples == summary.ticks == 1000
    assert run.position.shape == run.torque.shape == (1000,)


def test_settings_as_a_mapping_are_checked_as_a_file_is() -> None:
    with pytest.raises(drive.ConfigError, match=r"^settings: controller.k1: expected a number from 1e-06"):
        drive.Loop(can.Bus(interface="virtual", channel="api-bad"), {"controller": {"k1": -1}})


@pytest.mark.parametrize(
    "profile",
    [
        {"profile": "odrive", "firmware": "0.5.6", "node_id": 3},
        {"profile": "cia402", "node_id": 1, "rated_torque": 1.0},
    ],
    ids=["odrive-0.5.6", "cia402"],
)
def test_the_loop_runs_any_profile_on_the_bus_given(profile: dict[str, object]) -> None:
    bus = can.Bus(interface="emulator", torque_limit=1.0, **profile)
    own = {k: v for k, v in profile.items() if k != "rated_torque"}  # a CiA 402 drive says its own
    clock = "local" if profile["profile"] == "cia402" else "drive"
    try:
        settings = {**own, "clock": clock, "telemetry_every": 0, "controller": {"torque_limit": 1.0}}
        with drive.Loop(bus, settings) as loop:
            loop.run(seconds=0.5)
        assert bus.nodes[0].state == "Disabled"
    finally:
        bus.shutdown()
    summary = loop.summary()
    # a local clock skips the periods a stall took (periods_skipped): the run still ends on time
    assert summary.stop_reason == "duration reached" and summary.ticks + summary.periods_skipped == 500


def test_telemetry_on_a_drives_own_ids_is_refused() -> None:
    """The built-in telemetry's second frame is 0x201: CiA 402 node 1's RPDO1, which the
    drive would take as a controlword (it disabled itself 11 ticks in, before telemetry
    was off by default for the profiles other than the built-in one)."""
    bus = can.Bus(interface="virtual", channel="api-telemetry")
    try:
        with pytest.raises(drive.ConfigError) as caught:
            drive.Loop(
                bus,
                {
                    "profile": "cia402",
                    "node_id": 1,
                    "rated_torque": 1.0,
                    "telemetry_every": 10,
                    "controller": {"torque_limit": 1.0},
                },
            )
    finally:
        bus.shutdown()
    assert str(caught.value) == (
        "telemetry_every: the telemetry's frames would go out on 0x201 (RPDO1), an id of the cia402 "
        "drive axis0: set telemetry_every: 0"
    )
