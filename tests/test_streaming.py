"""Per-tick statistics in fixed memory, against numpy on the whole record; and a run long
enough to see a per-tick leak, measured with tracemalloc."""

from __future__ import annotations

import math
import signal
import struct
import threading
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from drive.runtime.streaming import Histogram, TailRms


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_histogram_percentiles_are_within_one_bucket_of_the_exact_ones(seed: int) -> None:
    rng = np.random.default_rng(seed)
    values = np.concatenate(
        [rng.lognormal(np.log(20_000), 0.5, 20_000), rng.integers(0, 200, 500), [5e9]]
    ).astype(np.int64)
    h = Histogram()
    for v in values:
        h.add(int(v))
    assert h.count == values.size and h.max == values.max()
    for q in (1.0, 50.0, 90.0, 99.0, 99.9):
        exact = float(np.percentile(values, q, method="inverted_cdf"))
        assert h.percentile(q) == pytest.approx(exact, rel=1 / 64, abs=1.0), q
    summary = h.summary_us()
    assert summary["max"] == pytest.approx(5e6)


def test_small_durations_have_a_bucket_each_and_an_empty_histogram_says_nan() -> None:
    h = Histogram()
    assert math.isnan(h.percentile(50.0)) and math.isnan(h.summary_us()["max"])
    for v in (3, 3, 7, 100):
        h.add(v)
    assert [h.percentile(q) for q in (25.0, 50.0, 75.0, 100.0)] == [3.0, 3.0, 7.0, 100.0]


@pytest.mark.parametrize("count", [0, 1, 7, 4095, 4096, 50_000])
def test_tail_rms_is_exact_while_it_has_room_and_within_a_block_after(count: int) -> None:
    rng = np.random.default_rng(count)
    x = rng.normal(0.0, 1.0, count) * np.linspace(1.0, 3.0, count)  # growing: the tail matters
    tail = TailRms(room=4096)
    for v in x:
        tail.add(float(v))
    rms, largest = tail.tail(0.2)
    exact = x[int(0.8 * count) :]
    if count == 0:
        assert math.isnan(rms) and math.isnan(largest)
        return
    if count <= 4096:
        assert rms == pytest.approx(float(np.sqrt(np.mean(exact * exact))), rel=1e-12)
        assert largest == float(np.max(np.abs(exact)))
    else:  # the tail starts up to one block (count / 2048 values) earlier
        assert rms == pytest.approx(float(np.sqrt(np.mean(exact * exact))), rel=2e-3)
        assert largest >= float(np.max(np.abs(exact)))


def test_a_nan_in_the_tail_shows() -> None:
    tail = TailRms(room=4)
    for v in (1.0, 2.0, float("nan"), 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0):
        tail.add(v)
    rms, largest = tail.tail(1.0)
    assert math.isnan(rms) and math.isnan(largest)


def test_a_long_run_allocates_nothing_per_tick() -> None:
    """30,000 ticks through the in-process emulator bus (controller, drive and plant in this
    process): what is allocated and kept between tick 5,000 and tick 30,000 stays under
    256 KiB (per-tick lists kept about 160 bytes a tick: 4 MB here)."""
    from drive.runtime.app import run_controller

    marks: dict[int, int] = {}

    def progress(loop: object) -> None:
        ticks = loop.stats.ticks  # type: ignore[attr-defined]
        if ticks in (5_000, 30_000):
            marks[ticks] = tracemalloc.get_traced_memory()[0]

    import drive.runtime.app as app

    shown = app.show_progress
    app.show_progress = progress  # called every quarter second of drive time, here
    tracemalloc.start()
    try:
        summary = run_controller(
            None,
            {"duration_s": 30.0, "telemetry_every": 0},
            {"interface": "emulator", "channel": "default"},
            threading.Event(),
            progress=True,
        )
    finally:
        tracemalloc.stop()
        app.show_progress = shown
    assert summary.error is None and summary.ticks == 30_000
    assert marks[30_000] - marks[5_000] < 256 * 1024, marks


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".mcap"])
def test_the_traffic_log_reaches_the_file_while_the_run_goes_on(tmp_path: Path, suffix: str) -> None:
    """Without a close (a process killed with SIGKILL gets none), what was logged is in the
    file within the flush period: BLF alone would hold its 128 KiB container (here all of
    it) until the end."""
    import time

    import can

    from drive.runtime.traffic_log import TrafficLog

    path = tmp_path / f"t{suffix}"
    log = TrafficLog(path)
    try:
        for k in range(300):
            log(can.Message(arbitration_id=0x102, data=bytes([k % 256]) * 8, timestamp=1e9 + k * 1e-3))
        deadline = time.monotonic() + 10.0
        readable = 0
        while readable < 300 and time.monotonic() < deadline:
            time.sleep(0.02)
            try:
                readable = sum(1 for _ in can.LogReader(str(path)))
            except (struct.error, ValueError):  # caught in the middle of a write: look again
                continue
        assert readable == 300
    finally:
        log.close()
    assert sum(1 for _ in can.LogReader(str(path))) == 300


_KILLED_MID_RUN = """
import os, signal, sys, time
import can
from drive.runtime.traffic_log import TrafficLog

log = TrafficLog(sys.argv[1])
t0 = float(sys.argv[2])
for k in range(300):
    log(can.Message(arbitration_id=0x102, data=bytes([k % 256]) * 8, timestamp=t0 + k * 1e-3))
deadline = time.monotonic() + 10.0
while log._mark.frames < 300 and time.monotonic() < deadline:  # the writer's flush, seen
    time.sleep(0.01)
os.kill(os.getpid(), signal.SIGKILL)  # no close, no flush, no header written at the end
"""


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".mcap"])
def test_a_log_cut_off_by_sigkill_reads_back_with_its_true_timestamps(tmp_path: Path, suffix: str) -> None:
    """BLF writes its start time into its header only when it closes: a controller killed
    with SIGKILL left a file whose frames read back as of 1970."""
    import subprocess
    import sys
    import time

    import can

    path = tmp_path / f"killed{suffix}"
    t0 = round(time.time(), 3)
    proc = subprocess.run([sys.executable, "-c", _KILLED_MID_RUN, str(path), repr(t0)], timeout=60)
    assert proc.returncode == -signal.SIGKILL
    absolute = {"relative_timestamp": False} if suffix == ".asc" else {}  # python-can's ASC default
    stamps = [msg.timestamp for msg in can.LogReader(str(path), **absolute)]
    assert len(stamps) == 300
    if suffix == ".asc":  # python-can dates an ASC file when its writer opens, not at the first frame
        assert max(abs(t - stamps[0] - k * 1e-3) for k, t in enumerate(stamps)) < 1e-5
        assert abs(stamps[0] - t0) < 5.0
    else:
        assert max(abs(t - (t0 + k * 1e-3)) for k, t in enumerate(stamps)) < 1e-5
