"""Counters and timings of a run, and the summary it ends with."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from drive.runtime.axis import Axis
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
    # in fixed memory, whatever the run's length
    jitter_ns: Histogram = field(default_factory=Histogram)
    compute_ns: Histogram = field(default_factory=Histogram)  # feedback read -> command encoded
    latency_ns: Histogram = field(default_factory=Histogram)  # feedback on the bus -> command sent


# The summary's fields, in the order ``drive run`` prints them (each run has the ones that
# apply; the demo and the command line add theirs, listed here too): defined once.
SUMMARY_FIELDS = (
    "ticks",
    "overruns",
    "stalls",
    "overruns_outside_stalls",
    "watchdog_faults",
    "invalid_frames",
    "repeated_frames",
    "refused_by_message",
    "feedback_lost",
    "samples_lost",
    "torque_inferred_samples",
    "error_frames",
    "bus_errors",
    "send_retries",
    "send_failures",
    "untrusted_timestamps",
    "saturation_reports",
    "saturation",
    "jitter_p50_us",
    "jitter_p99_us",
    "jitter_max_us",
    "tick_compute_p50_us",
    "tick_compute_p99_us",
    "rx_to_tx_p50_us",
    "rx_to_tx_p99_us",
    "theta1_hat",
    "theta2_hat",
    "rms_tracking_error",
    "max_tracking_error",
    "last_sample",
    "drive_sample",
    "bus_load",
    "stop_reason",
    "drive_fault",
    "log_file",
    "log_frames",
    "log_unlogged_frames",
    "run_dir",
    "error",
)


def summary(
    stats: LoopStats,
    counts: SupervisorCounts,
    port: PortCounts,
    axes: list[Axis],
    stop_reason: str,
    error: str | None,
) -> dict[str, Any]:
    """The run's summary: timings, what was refused or lost, the first axis's estimates
    (every axis's under ``axes`` when there are several); tracking errors over the last
    20 % of the answered samples."""
    jitter = stats.jitter_ns.summary_us()
    compute = stats.compute_ns.summary_us()
    latency = stats.latency_ns.summary_us()
    out: dict[str, Any] = {
        "ticks": stats.ticks,
        "overruns": stats.overruns,
        "stalls": stats.stalls,
        "overruns_outside_stalls": stats.overruns - stats.overruns_in_stalls,
        "invalid_frames": counts.invalid_frames,
        "repeated_frames": counts.repeated_frames,
        "feedback_lost": sum(a.profile.lost for a in axes),
        "error_frames": port.error_frames,
        "bus_errors": dict(port.bus_errors),
        "send_retries": port.send_retries,
        "send_failures": port.send_failures,
        "untrusted_timestamps": port.untrusted_timestamps,
        "jitter_p50_us": jitter["p50"],
        "jitter_p99_us": jitter["p99"],
        "jitter_max_us": jitter["max"],
        "tick_compute_p50_us": compute["p50"],
        "tick_compute_p99_us": compute["p99"],
        "rx_to_tx_p50_us": latency["p50"],
        "rx_to_tx_p99_us": latency["p99"],
        **axes[0].summary(),
        "stop_reason": stop_reason,
        "drive_fault": counts.drive_fault,
        "saturation_reports": counts.saturation_reports,
        "saturation": counts.last_saturation or None,
        "refused_by_message": dict(counts.by_message),
        "error": error,
    }
    if len(axes) > 1:
        out["axes"] = {axis.name: axis.summary() for axis in axes}
    return out
