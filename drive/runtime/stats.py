"""Counters and timings of a run, and the summary it ends with."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from drive.runtime.axis import Axis, AxisSummary
from drive.runtime.port import PortCounts
from drive.runtime.streaming import Histogram
from drive.runtime.supervisor import SupervisorCounts

STALL_NS = 2_000_000  # a wake-up later than this is a stall of the host


@dataclass
class LoopStats:
    """Per-tick timings (perf counter ns) and counts of the loop itself."""

    ticks: int = 0
    overruns: int = 0  # ticks whose command went out more than a period after the feedback (or wake-up)
    stalls: int = 0  # ticks woken more than STALL_NS late: the host, not the loop
    overruns_in_stalls: int = 0
    periods_skipped: int = 0  # local clock: deadlines a stall passed, not made up (clocks.LocalClock)
    # in fixed memory, whatever the run's length
    jitter_ns: Histogram = field(default_factory=Histogram)
    compute_ns: Histogram = field(default_factory=Histogram)  # feedback read -> command encoded
    latency_ns: Histogram = field(default_factory=Histogram)  # feedback on the bus -> command sent


@dataclass
class RunSummary:
    """How a run went, its fields in the order ``drive run`` prints them; a field the run
    did not have (no log, one axis) stays ``None``."""

    ticks: int = 0
    overruns: int = 0
    stalls: int = 0
    overruns_outside_stalls: int = 0
    periods_skipped: int = 0
    watchdog_faults: int | None = None  # the emulated drive's, where a demo ran one
    invalid_frames: int = 0
    repeated_frames: int = 0
    refused_by_message: dict[str, int] = field(default_factory=dict)
    feedback_lost: int = 0
    late_replies: int = 0  # replies told late by their time (a drive that answers each frame)
    samples_lost: int = 0
    torque_inferred_samples: int = 0
    envelope_braking: int = 0  # samples the envelope braked the axis for its window
    error_frames: int = 0
    bus_errors: dict[str, int] = field(default_factory=dict)
    send_retries: int = 0
    send_failures: int = 0
    untrusted_timestamps: int = 0
    extended_frames: int = 0  # 29-bit frames on the bus: someone else's, not read
    saturation_reports: int = 0
    saturation: str | None = None
    jitter_p50_us: float = math.nan
    jitter_p99_us: float = math.nan
    jitter_max_us: float = math.nan
    tick_compute_p50_us: float = math.nan
    tick_compute_p99_us: float = math.nan
    rx_to_tx_p50_us: float = math.nan
    rx_to_tx_p99_us: float = math.nan
    theta1_hat: float = math.nan  # the first axis's, as in AxisSummary
    theta2_hat: float = math.nan
    terms: dict[str, float] | None = None  # the first axis's position terms, N m (controller.terms)
    rms_tracking_error: float = math.nan
    max_tracking_error: float = math.nan
    last_sample: int | None = None
    drive_sample: int | None = None
    bus_load: float | None = None
    stop_reason: str = ""
    zero_torque: str | None = None  # what became of the safe stop's zero torque, and why
    drive_fault: str | None = None
    log_file: str | None = None
    log_frames: int | None = None
    log_unlogged_frames: int | None = None
    run_dir: str | None = None
    error: str | None = None  # what stopped the run early (a safety fault, a bus failure)
    axes: dict[str, AxisSummary] | None = None  # every axis's, when there are several
    notes: list[str] = field(default_factory=list)  # what the real-time set-up could not do
    emulator: dict[str, Any] | None = None  # the emulated drive's own report (the demo)
    plots: list[str] | str | None = None  # the demo's plots, or why there are none

    def as_dict(self) -> dict[str, Any]:
        """The summary as JSON takes it, in field order."""
        return asdict(self)


def summary(
    stats: LoopStats,
    counts: SupervisorCounts,
    port: PortCounts,
    axes: list[Axis],
    stop_reason: str,
    error: str | None,
) -> RunSummary:
    """The run's summary: timings, what was refused or lost, the first axis's estimates
    (every axis's under ``axes`` when there are several)."""
    jitter = stats.jitter_ns.summary_us()
    compute = stats.compute_ns.summary_us()
    latency = stats.latency_ns.summary_us()
    first = axes[0].summary()
    return RunSummary(
        ticks=stats.ticks,
        overruns=stats.overruns,
        stalls=stats.stalls,
        overruns_outside_stalls=stats.overruns - stats.overruns_in_stalls,
        periods_skipped=stats.periods_skipped,
        invalid_frames=counts.invalid_frames,
        repeated_frames=counts.repeated_frames,
        feedback_lost=sum(a.profile.lost for a in axes),
        late_replies=sum(a.profile.late for a in axes),
        error_frames=port.error_frames,
        bus_errors=dict(port.bus_errors),
        send_retries=port.send_retries,
        send_failures=port.send_failures,
        untrusted_timestamps=port.untrusted_timestamps,
        extended_frames=port.extended_frames,
        jitter_p50_us=jitter["p50"],
        jitter_p99_us=jitter["p99"],
        jitter_max_us=jitter["max"],
        tick_compute_p50_us=compute["p50"],
        tick_compute_p99_us=compute["p99"],
        rx_to_tx_p50_us=latency["p50"],
        rx_to_tx_p99_us=latency["p99"],
        **asdict(first),
        stop_reason=stop_reason,
        drive_fault=counts.drive_fault,
        saturation_reports=counts.saturation_reports,
        saturation=counts.last_saturation or None,
        refused_by_message=dict(counts.by_message),
        error=error,
        axes={axis.name: axis.summary() for axis in axes} if len(axes) > 1 else None,
    )
