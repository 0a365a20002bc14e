"""MCAP logs: frames through python-can's own Logger and LogReader, a run's decoded channels
read back by the ``mcap`` package's reader and held to their JSON Schemas, a torn file, and
tune reading MCAP as it reads BLF."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

pytest.importorskip("mcap")
jsonschema = pytest.importorskip("jsonschema")

from mcap.reader import make_reader  # noqa: E402

from drive.runtime import mcap_log  # noqa: E402
from tests.conftest import lockstep_loop  # noqa: E402

T0 = 1798000000.0
FRAMES = [
    can.Message(timestamp=T0 + 0.000123, arbitration_id=0x101, data=b"\x01\x02", is_rx=True, channel="vcan0"),
    can.Message(timestamp=T0 + 0.0012345678, arbitration_id=0x1ABCDEF, is_extended_id=True, data=bytes(8),
                is_rx=False),
    can.Message(timestamp=T0 + 0.002, arbitration_id=0x7FF, is_fd=True, bitrate_switch=True,
                error_state_indicator=True, data=bytes(range(64)), channel=1),
    can.Message(timestamp=T0 + 0.003, arbitration_id=0x123, is_remote_frame=True, dlc=4),
    can.Message(timestamp=T0 + 0.004, is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True),
]  # fmt: skip

FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_rx", "is_fd", "bitrate_switch",
          "error_state_indicator", "is_remote_frame", "is_error_frame", "dlc", "data", "channel")  # fmt: skip


def test_frames_read_back_through_python_can_exactly_as_written(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    mcap_log.register()
    with can.Logger(str(path)) as writer:
        for msg in FRAMES:
            writer.on_message_received(msg)
    back = list(can.LogReader(str(path)))

    def fields(frames: list[can.Message]) -> list[list[object]]:
        return [[getattr(m, f) for f in FIELDS] for m in frames]

    assert fields(back) == fields(FRAMES)
    with path.open("rb") as f:  # and mcap's own reader sees one JSON channel with its schema
        summary = make_reader(f).get_summary()
    assert summary is not None
    [channel] = summary.channels.values()
    assert (channel.topic, channel.message_encoding) == ("/can", "json")
    assert summary.schemas[channel.schema_id].encoding == "jsonschema"


def test_a_torn_file_reads_back_up_to_its_last_written_chunk(tmp_path: Path) -> None:
    path = tmp_path / "torn.mcap"
    writer = mcap_log.McapWriter(str(path))
    ends = []
    for i in range(1000):
        msg = can.Message(timestamp=1.0 + i, arbitration_id=i % 0x800, data=bytes([i % 256]))
        writer.on_message_received(msg)
        if i % 100 == 99:
            ends.append(writer.end_chunk())
    writer.stop()
    data = path.read_bytes()
    for cut in [*ends, *(e + 37 for e in ends[:-1]), len(data) - 10]:  # 37: into the next chunk
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        frames = list(can.LogReader(str(tmp_path / "cut.mcap")))
        expected = 100 * sum(e <= cut for e in ends)
        assert len(frames) == expected, cut
        assert [m.data[0] for m in frames] == [i % 256 for i in range(expected)]


def test_a_file_that_is_not_mcap_is_refused_not_read_as_empty(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"not an mcap file at all, but long enough")
    with pytest.raises(Exception, match="magic"):
        list(mcap_log.McapReader(str(path)))


def _messages(path: Path) -> dict[str, list[dict[str, object]]]:
    """Every message by topic, each validated against its channel's JSON Schema."""
    out: dict[str, list[dict[str, object]]] = {}
    validators: dict[int, object] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema"
            if schema.id not in validators:
                body = json.loads(schema.data)
                jsonschema.validators.validator_for(body).check_schema(body)
                validators[schema.id] = jsonschema.validators.validator_for(body)(body)
            body = json.loads(message.data, parse_constant=_not_json)  # NaN: JSON.parse refuses it
            validators[schema.id].validate(body)  # type: ignore[attr-defined]
            out.setdefault(channel.topic, []).append(body)
    return out


def test_a_run_logged_to_mcap_holds_every_channel_each_message_valid(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    settings = {"controller": {"k1": 7.0, "terms": {"load": True}}, "reference": {"type": "chirp"}}
    summary = lockstep_loop({"plant": "coulomb"}, settings, 1.0, log)
    topics = _messages(log)
    assert set(topics) == {"/can", "/loop", "/axis/axis0", "/axis/axis0/state"}
    assert len(topics["/can"]) == summary.log_frames
    ticks = topics["/loop"]
    assert [t["tick"] for t in ticks] == list(range(1, summary.ticks + 1))  # every tick, none lost
    axis = topics["/axis/axis0"]
    assert len(axis) == summary.ticks
    assert [a["sample"] for a in axis] == list(range(summary.ticks))
    last = axis[-1]
    assert last["theta1"] == pytest.approx(summary.theta1_hat)
    assert last["theta2"] == pytest.approx(summary.theta2_hat)
    assert set(last["terms"]) == {"load"}  # type: ignore[arg-type]
    assert last["error"] == pytest.approx(last["reference"] - last["position"])  # type: ignore[operator]
    states = [s["state"] for s in topics["/axis/axis0/state"]]
    assert states[0] == "Enabled" and states[-1] == "Disabled"
    with log.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(meta["settings"]["settings"])["controller"]["k1"] == 7.0
    assert json.loads(meta["summary"]["ticks"]) == summary.ticks
    assert meta["summary"]["stop_reason"] == "duration reached"


def test_tune_reads_an_mcap_log_as_it_reads_the_same_frames_in_blf(tmp_path: Path) -> None:
    from drive.tuning.tune import tune

    log = tmp_path / "run.mcap"
    lockstep_loop({"plant": "lugre"}, {"controller": {"k1": 3.0}}, 2.0, log)
    blf = tmp_path / "run.blf"
    with can.Logger(str(blf)) as writer:  # python-can's own conversion, frame by frame
        for msg in can.LogReader(str(log)):
            writer.on_message_received(msg)
    (tmp_path / "run.blf.run.json").write_bytes((tmp_path / "run.mcap.run.json").read_bytes())
    from_mcap = tune(log, None, None, [1.0, 3.0, 7.0], None, progress=False)
    from_blf = tune(blf, None, None, [1.0, 3.0, 7.0], None, progress=False)
    assert from_mcap["candidates"] == from_blf["candidates"]
    assert from_mcap["candidates"] and from_mcap["warning"] == from_blf["warning"]


def _not_json(word: str) -> None:
    raise ValueError(f"{word} in a message: not JSON")


def test_a_lockstep_run_longer_than_the_ring_keeps_every_row_though_its_publisher_sleeps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Run faster than real time, the loop outran the channels' thread and overwrote rows it
    had not taken (one in six over a 30 s soak); in lockstep, with no deadline, the tick
    lets it catch up instead.  Here its thread never wakes in the run (a period of an hour):
    5000 ticks through a ring of 4096 rows, every one in the file."""
    from drive.runtime import publish

    monkeypatch.setattr(publish, "PUBLISH_S", 3600.0)
    monkeypatch.setattr(publish.Publisher.__init__, "__defaults__", (3600.0,))
    log = tmp_path / "run.mcap"
    summary = lockstep_loop({"plant": "coulomb"}, {}, 5.0, log)
    ticks = [t["tick"] for t in _messages(log)["/loop"]]
    assert summary.ticks == 5000 and ticks == list(range(1, 5001))


class _Held(can.Listener):
    """A writer held up on its first frame until ``held`` is set."""

    def __init__(self, inner: can.Listener) -> None:
        import threading

        self.inner, self.held = inner, threading.Event()

    def on_message_received(self, msg: can.Message) -> None:
        self.held.wait(30)
        self.inner.on_message_received(msg)

    def stop(self) -> None:
        self.inner.stop()


@pytest.mark.parametrize("lockstep", [True, False])
def test_in_lockstep_the_loop_waits_for_a_traffic_log_a_backlog_behind_and_in_real_time_never(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, lockstep: bool
) -> None:
    """A writer held up on its first frame: in lockstep the caller stops once
    LOCKSTEP_BACKLOG frames wait (its memory bounded: a 4-minute soak grew by 101 MiB
    before), and goes on as the writer does; in real time it never waits."""
    import threading
    import time

    from drive.runtime import traffic_log

    monkeypatch.setattr(traffic_log, "LOCKSTEP_BACKLOG", 5)
    log = traffic_log.TrafficLog(tmp_path / "run.blf", lockstep=lockstep)
    held = _Held(log.writer)
    log.writer = held
    frames = [can.Message(arbitration_id=0x100 + i, timestamp=T0 + i) for i in range(8)]
    sender = threading.Thread(target=lambda: [log(m) for m in frames])
    sender.start()
    if lockstep:  # the writer holds the first; five wait; the seventh call waits for room
        deadline = time.monotonic() + 30
        while log.count < 7 and time.monotonic() < deadline:
            time.sleep(0.001)
        assert log.count == 7 and sender.is_alive() and log._queue.qsize() == 5
    else:
        sender.join(30)
        assert not sender.is_alive() and log.count == 8
    held.held.set()
    sender.join(30)
    log.close()
    assert log.logged == 8
