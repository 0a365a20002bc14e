"""How a process asks the kernel for real time (``realtime:`` in both programs' settings)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from drive.settings.schema import Checked, Ranges


@dataclass(frozen=True)
class RealtimeSettings(Checked):
    """How the loop asks the kernel for real time; each is measured in the benchmark."""

    RANGES: ClassVar[Ranges] = {
        "fifo_priority": (1, 99),
        "cpu": (0, 4095),
        "timer_slack_ns": (1, 10_000_000),
    }

    gc_freeze: bool = True
    fifo_priority: int | None = None  # SCHED_FIFO at this priority
    cpu: int | None = None  # pinned to this CPU
    timer_slack_ns: int | None = None  # prctl(PR_SET_TIMERSLACK): how late a sleep may end
    lock_memory: bool = False  # mlockall: no page faults in the loop
