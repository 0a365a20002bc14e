"""The rings the tick writes the decoded channels into: rows and frames read back as
written, in this process or through the shared mapping another opens, and a reader that
falls a ring behind told how much it lost."""

from __future__ import annotations

import json
import math

import can

from drive.runtime.channels import AxisSpec, Channels
from drive.runtime.rings import FINAL, Block, Faults, FrameRing, Ring, faults_bytes, frames_bytes, ring_bytes

FRAMES = [
    can.Message(timestamp=1798000000.000123, arbitration_id=0x101, data=b"\x01\x02", is_rx=True),
    can.Message(timestamp=1798000000.25, arbitration_id=0x1ABCDEF, is_extended_id=True, data=bytes(8)),
    can.Message(timestamp=1798000000.5, arbitration_id=0x7FF, is_fd=True, bitrate_switch=True,
                error_state_indicator=True, data=bytes(range(64))),
    can.Message(timestamp=1798000000.75, arbitration_id=0x123, is_remote_frame=True, dlc=4),
    can.Message(timestamp=1798000001.0, is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True),
]  # fmt: skip
FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_rx", "is_fd", "bitrate_switch",
          "error_state_indicator", "is_remote_frame", "is_error_frame", "dlc", "data")  # fmt: skip


def fields(frames: list[can.Message]) -> list[list[object]]:
    return [[getattr(m, f) for f in FIELDS] for m in frames]


def test_frames_read_back_as_written_through_a_second_mapping_of_the_same_memory() -> None:
    writer = Block(frames_bytes(8), shared=True)
    ring = FrameRing(writer.take(frames_bytes(8)), slots=8)
    reader_block = Block(writer.size, fd=writer.fd)  # as the live view's process maps it
    reader = FrameRing(reader_block.take(frames_bytes(8)), slots=8)
    for msg in FRAMES:
        ring.add(msg)
    seen, lost, got = reader.since(0)
    assert (seen, lost) == (5, 0)
    assert fields(got) == fields(FRAMES)
    for msg in FRAMES * 2:  # ten more into eight slots: the reader, at 5, lost the oldest
        ring.add(msg)
    seen, lost, got = reader.since(seen)
    assert seen == 15 and lost == 3 and len(got) == 7  # one slot of slack: the one being written
    assert fields(got) == fields((FRAMES * 2)[3:])


def test_a_ring_of_rows_counts_what_a_reader_lost_behind_the_writer() -> None:
    block = Block(ring_bytes(3, 4))
    ring = Ring(3, 4, block.take(ring_bytes(3, 4)))
    for n in range(10):  # written as the tick writes: the row, then the count
        i = (n % 4) * 3
        ring.data[i : i + 3] = memoryview(bytearray(8 * 3)).cast("d")
        ring.data[i] = float(n)
        ring._count[0] = n + 1
    seen, lost, rows = ring.since(0)
    assert (seen, lost) == (10, 7) and [r[0] for r in rows] == [7.0, 8.0, 9.0]
    assert ring.since(10) == (10, 0, [])


def test_a_fault_s_text_is_kept_whole_or_cut_at_its_room() -> None:
    faults = Faults(2, Block(faults_bytes(2)).take(faults_bytes(2)))
    faults.set(1, "Watchdog")
    assert (faults.get(0), faults.get(1)) == ("", "Watchdog")
    faults.set(1, "x" * 500)
    assert faults.get(1) == "x" * 120


def test_a_row_becomes_its_messages_and_a_final_row_the_states_alone() -> None:
    spec = [AxisSpec("pitch", ("load",))]
    channels = Channels(spec, 0.001, 1_000, lambda i: "None")
    row = [5_000.0, 3.0, 40_000.0, 90_000.0, 1_000.0, 0.0, 0.0]  # t_in, tick, compute, latency, late, ...
    row += [2.0, 0.5, 0.75, 0.25, 1.5, math.nan, 0.1, 0.4, 1.0, 0.01, 1.0, 0.3]  # an axis, then its term
    out = list(channels.messages(row))
    assert [(t, n) for t, n, _ in out] == [
        ("/loop", 6_000),
        ("/axis/pitch", 6_000),
        ("/axis/pitch/state", 6_000),
    ]
    loop, axis, state = (json.loads(d) for _, _, d in out)
    assert loop == {
        "tick": 3,
        "compute_us": 40.0,
        "latency_us": 90.0,
        "late_us": 1.0,
        "overruns": 0,
        "stalls": 0,
    }
    assert axis["applied"] is None  # NaN, which JSON has not
    assert axis["time"] == 0.002 and axis["terms"] == {"load": 0.3}
    assert state == {"state": "Enabled", "fault": "None", "sample": 2}
    assert list(channels.messages(row))[2:] == []  # the same state is not said again
    final = [*row]
    final[1], final[7], final[17] = FINAL, -1.0, 0.0  # no tick, no sample: Disabled
    out = list(channels.messages(final))
    assert [t for t, _, _ in out] == ["/axis/pitch/state"]
    assert json.loads(out[0][2])["state"] == "Disabled"
