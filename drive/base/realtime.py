"""The real-time set-up of a process: scheduling policy, CPU, memory, collector."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os

PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30  # prctl(2)
MCL_CURRENT, MCL_FUTURE = 1, 2  # mlockall(2)


def _threads() -> list[int]:
    """The kernel's ids of this process's threads (this one alone where /proc is absent)."""
    try:
        return [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


class RealtimeSetup:
    """Freeze the garbage collector and, where permitted, set the timer slack, lock memory,
    ask for SCHED_FIFO and a CPU.  What is not granted is noted, not fatal."""

    def __init__(
        self,
        gc_freeze: bool = True,
        fifo_priority: int | None = None,
        cpu: int | None = None,
        timer_slack_ns: int | None = None,
        lock_memory: bool = False,
    ):
        self.gc_freeze = gc_freeze
        self.fifo_priority = fifo_priority
        self.cpu = cpu
        self.timer_slack_ns = timer_slack_ns
        self.lock_memory = lock_memory
        self.notes: list[str] = []
        self._gc_was_enabled = gc.isenabled()
        self._policies: dict[int, tuple[int, os.sched_param]] = {}  # each thread's, before
        # what else is given back on exit: a program that runs a loop (drive.Loop) and goes
        # on, and every process it starts after, would otherwise stay on one CPU (a test
        # suite's later subprocesses ran two cores' work on one, and missed their deadlines)
        self._affinity: set[int] | None = None
        self._slack: int | None = None
        self._locked = False

    def __enter__(self) -> RealtimeSetup:
        if self.gc_freeze:
            gc.collect()
            gc.freeze()
            gc.disable()
        if self.fifo_priority is not None:
            # every thread of the process, not this one alone: a thread left at the default
            # policy, preempted by another program while it holds the GIL, would hold up the
            # loop as long (a priority inversion), which no priority of the loop's cures
            try:
                for tid in _threads():
                    was = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(self.fifo_priority))
                    self._policies[tid] = was
            except (PermissionError, OSError, AttributeError) as exc:
                self.notes.append(f"SCHED_FIFO not granted ({exc}); running with the default policy")
        if self.cpu is not None:
            try:
                cpus = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {self.cpu})
                self._affinity = cpus
            except (OSError, AttributeError) as exc:
                self.notes.append(f"CPU affinity {self.cpu} not set ({exc})")
        if self.timer_slack_ns is not None:
            was_slack = _libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
            if _libc().prctl(PR_SET_TIMERSLACK, self.timer_slack_ns, 0, 0, 0):
                self.notes.append(f"timer slack not set ({os.strerror(ctypes.get_errno())})")
            elif was_slack > 0:
                self._slack = was_slack
        if self.lock_memory:
            if _libc().mlockall(MCL_CURRENT | MCL_FUTURE):
                self.notes.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
            else:
                self._locked = True
        return self

    def __exit__(self, *exc: object) -> None:
        for tid, (policy, param) in self._policies.items():
            with contextlib.suppress(OSError):  # a thread that has ended since
                os.sched_setscheduler(tid, policy, param)
        self._policies.clear()
        if self._affinity is not None:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, self._affinity)
            self._affinity = None
        if self._slack is not None:
            _libc().prctl(PR_SET_TIMERSLACK, self._slack, 0, 0, 0)
            self._slack = None
        if self._locked:
            _libc().munlockall()
            self._locked = False
        if self.gc_freeze:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
