"""The emulated drives of a served bus in a process of their own (``serve.drive_process``).

The parent, ``emulator run``, serves the bus; this process runs its drives in real time,
each on a thread of its own with its link to the bus (:mod:`emulator.bus.link`), so that
no client's traffic, however heavy, takes a drive's interpreter or CPU time from it: the
server's thread parses clients' text in its own process.

The parent starts it with the links' descriptors inherited, writes the drives' settings
to its standard input, and reads ``ready`` when the drives are built and their clocks about
to start; at the end, one JSON line of each drive's report.  It ends when a drive reaches
its duration, when its links close, or when its standard input does (the parent's end,
however it dies).  Signals to the process group are the parent's to act on: this process
stops with it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from typing import IO, TYPE_CHECKING, Any

from drive.errors import BusError

if TYPE_CHECKING:
    from drive.settings.emulator import EmulatorSettings
    from emulator.drives.node import DriveNode

READY = "ready"


def run_threads(nodes: list[DriveNode], stop: threading.Event) -> list[dict[str, Any]]:
    """Each node on a thread of its own; one node's end (its duration) ends them all.  This
    thread, the one signals interrupt, only waits for the end: a node blocked in a queue's
    timed get on it was seen to miss a SIGTERM's wake-up (CPython's SimpleQueue.get,
    interrupted, waited on past its timeout)."""
    results: list[dict[str, Any]] = [{} for _ in nodes]

    def run_node(i: int) -> None:
        try:
            results[i] = nodes[i].run()
        finally:
            stop.set()

    threads = [threading.Thread(target=run_node, args=(i,), daemon=True) for i in range(len(nodes))]
    for t in threads:
        t.start()
    while not stop.wait(0.25):  # woken by a signal, a node's end or the parent's
        pass
    for t in threads:
        t.join(timeout=5)
    return results


class DrivesApart:
    """The parent's handle on the drives' process: started with the drives' settings and
    the drive ends of their links; ``stop`` is set when the process ends its run."""

    def __init__(
        self, per_axis: list[EmulatorSettings], links: list[socket.socket], stop: threading.Event
    ) -> None:
        fds = [s.fileno() for s in links]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "emulator.bus.apart"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            pass_fds=fds,
        )
        for s in links:  # the child's now: its end of each link closes with it
            s.close()
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._stdin: IO[bytes] = self.proc.stdin
        self._stdout: IO[bytes] = self.proc.stdout
        self._stop = stop
        self.results: list[dict[str, Any]] | None = None
        # as plain data, checked again there: a compiled build's settings do not unpickle
        # (mypyc's frozen classes), and what each has cached (its codec) is rebuilt there
        said = {"axes": [dataclasses.asdict(s) for s in per_axis], "fds": fds}
        self._stdin.write(json.dumps(said).encode() + b"\n")
        self._stdin.flush()

    def wait_ready(self) -> None:
        """Until its drives are built (their imports and plants take a second); raises
        BusError if it exits first."""
        line = self._stdout.readline().decode().strip()
        if line != READY:
            raise BusError(
                f"the emulated drives' process exited with code {self.proc.wait()} before its drives "
                "ran (its error is above)"
            )
        threading.Thread(target=self._read_results, daemon=True).start()

    def _read_results(self) -> None:
        line = self._stdout.readline()
        with contextlib.suppress(ValueError):
            self.results = json.loads(line)
        self._stop.set()

    def finish(self) -> list[dict[str, Any]]:
        """End its run (its standard input closes) and each drive's report."""
        with contextlib.suppress(OSError):
            self._stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for _ in range(100):  # its last line is read by the reader's thread
            if self.results is not None or self._stdout.closed:
                break
            self._stop.wait(0.01)
        if self.results is None:
            return [{"error": f"the emulated drives' process ended with code {self.proc.returncode}"}]
        return self.results


def main() -> int:
    """The drives' process (the parent's :class:`DrivesApart` starts it)."""
    from drive.base.realtime import RealtimeSetup
    from drive.settings.emulator import EmulatorSettings
    from drive.settings.schema import from_mapping
    from emulator.bus.link import LinkBus
    from emulator.drives.node import DriveNode

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # the parent's to act on
        signal.signal(sig, signal.SIG_IGN)
    said = json.loads(sys.stdin.buffer.readline())
    per_axis = [from_mapping(EmulatorSettings, m, "the drives' settings") for m in said["axes"]]
    fds = said["fds"]
    stop = threading.Event()
    codec = per_axis[0].codec
    links = zip(per_axis, fds, strict=True)
    buses = [LinkBus(socket.socket(fileno=fd), f"drive {s.node_id}", stop) for s, fd in links]
    nodes = [DriveNode(s, bus, codec, stop=stop) for s, bus in zip(per_axis, buses, strict=True)]

    def watch_parent() -> None:  # unbuffered: a daemon thread in a buffered read holds its lock at exit
        while os.read(0, 4096):
            pass
        stop.set()

    threading.Thread(target=watch_parent, daemon=True).start()
    r = per_axis[0].realtime
    import gc

    gc.collect()
    gc.freeze()  # what is loaded now is never garbage (see emulator.cli)
    # a priority above the server's: a drive is a device of its own, which no load on the
    # wire takes time from; at one priority, a server busy parsing floods (SCHED_FIFO does
    # not share a CPU by turns) held the drives up 54 ms on CI's machine
    fifo = None if r.fifo_priority is None else min(99, r.fifo_priority + 1)
    with RealtimeSetup(False, fifo, r.cpu, r.timer_slack_ns, r.lock_memory) as rt:
        for note in rt.notes:
            print(f"emulator: note: the drives' process: {note}", file=sys.stderr)
        print(READY, flush=True)
        results = run_threads(nodes, stop)
    for bus in buses:
        bus.shutdown()
    print(json.dumps(results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
