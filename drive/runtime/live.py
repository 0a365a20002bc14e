"""A live view of the run in Foxglove (or Lichtblick), over the Foxglove WebSocket protocol.

The view is a process of its own (:mod:`drive.runtime.live_child`): ``foxglove-sdk``'s
server there serves the decoded channels (:mod:`drive.runtime.channels`) and every frame
(``/can``) on ``HOST:PORT``, 127.0.0.1:8765 unless another host is asked for by name.  The
tick writes its row, and the port each frame, into rings in memory the two processes share
(:mod:`drive.runtime.rings`); the child reads them every 10 ms and encodes and publishes
there.  So the tick never waits for it, nor for this interpreter's lock, which a thread
encoding JSON would hold for a millisecond at a time (measured: it doubled the p99 of
receive-to-send).  The SDK keeps a bounded queue for each client and drops its oldest
messages when a client reads too slowly, so a slow or vanished client costs the run
nothing; the child ends when its stdin closes (this process ended, however).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from drive.base.timesource import TimeSource
from drive.errors import ConfigError
from drive.runtime.channels import AxisSpec
from drive.runtime.rings import (
    FRAMES,
    ROWS,
    Block,
    FrameRing,
    TickRing,
    faults_bytes,
    frames_bytes,
    ring_bytes,
    row_width,
    terms_of,
)
from drive.settings.address import parse_address
from drive.settings.emulator import is_loopback

if TYPE_CHECKING:
    from drive.runtime.axis import Axis

Say = Callable[[str], None]
BACKLOG = 4096  # messages queued per client before its oldest are dropped
START_S = 30.0  # for the child's first word: a loaded host takes seconds to start Python


def need_sdk() -> None:
    if importlib.util.find_spec("foxglove") is None:
        raise ConfigError("foxglove: a live view needs foxglove-sdk: pip install 'friction-drive[foxglove]'")


def block_bytes(terms: list[int]) -> int:
    """The shared memory of a live view: the clock's offset, the rows, the faults, the frames."""
    return 8 + ring_bytes(row_width(terms), ROWS) + faults_bytes(len(terms)) + frames_bytes(FRAMES) + 64


class LiveView:
    """The live view's process, serving ``address``, with the rings of ``axes`` it reads."""

    def __init__(
        self, address: str, axes: list[AxisSpec], terms: list[int], dt: float, idle: bool = True
    ) -> None:
        """``idle``: the view's process yields the CPU to everything else (SCHED_IDLE)."""
        need_sdk()
        host, port = parse_address(address)
        self.block = Block(block_bytes(terms), shared=True)
        self.specs = axes
        self.terms = terms
        spec = {
            "host": host,
            "port": port,
            "backlog": BACKLOG,
            "fd": self.block.fd,
            "size": self.block.size,
            "dt": dt,
            "axes": [[a.name, list(a.terms)] for a in axes],
            "terms": terms,
            "idle": idle,
        }
        assert self.block.fd is not None
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "drive.runtime.live_child", json.dumps(spec)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            pass_fds=(self.block.fd,),
        )
        assert self.proc.stdout is not None
        said = self._first_word()
        if not said.startswith("serving "):
            self.close()
            why = said.removeprefix("error: ") or "the view's process ended without a word"
            raise ConfigError(f"foxglove: cannot serve on {host}:{port}: {why}")
        self.url = said.split()[-1]
        self.host, self.port = host, int(self.url.rsplit(":", 1)[1])
        self._offset = self.block.take(8).cast("q")
        self.ring: TickRing | None = None
        self.frames: FrameRing | None = None

    def _first_word(self) -> str:
        import selectors

        assert self.proc.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            if not sel.select(START_S):
                return f"its process said nothing in {START_S:g} s"
        return self.proc.stdout.readline().strip()

    @classmethod
    def serve(
        cls,
        address: str,
        axes: list[Axis],
        dt: float,
        say: Callable[[str], None],
        warn: Callable[[str], None],
        idle: bool = True,
    ) -> LiveView:
        """The view of ``axes`` on ``address``, said where it listens; a host beyond
        loopback warned of."""
        host, _ = parse_address(address)
        if not is_loopback(host):
            warn(f"foxglove: serving on {host}, beyond this machine: whoever reaches it sees the run")
        live = cls(address, [AxisSpec.of(a) for a in axes], terms_of(axes), dt, idle)
        say(f"foxglove: serving {live.url}")
        return live

    def rings(self, axes: list[Axis], clock: TimeSource) -> tuple[TickRing, FrameRing]:
        """The rings the run writes into (made once), the clock's offset to the wall's told."""
        if self.ring is None:
            self.ring = TickRing(axes, self.block)
            self.frames = FrameRing(self.block.take(frames_bytes(FRAMES)))
        self._offset[0] = round(clock.wall() * 1e9) - clock.ns()
        assert self.frames is not None
        return self.ring, self.frames

    def close(self) -> None:
        """The child takes the last rows, then ends (at most 5 s; else it is killed)."""
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(timeout=5.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None and not stream.closed:
                stream.close()
        self.block.close()
