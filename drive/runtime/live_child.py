"""The live view's own process: ``python -m drive.runtime.live_child SPEC`` (started by
:class:`drive.runtime.live.LiveView`, never by hand).

It serves Foxglove's WebSocket protocol with ``foxglove-sdk`` on the spec's host and port,
says ``serving ws://HOST:PORT`` (or ``error: WHY``) on its stdout, then every 10 ms reads
the rows and frames the run wrote into the shared memory it inherited (the spec's ``fd``)
and publishes them as JSON messages, one channel a topic, each with its JSON Schema.  It
ends when its stdin closes: the run is over, or its process died.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
from typing import Any

PERIOD_S = 0.01
NICE = 19


def main(argv: list[str]) -> int:
    spec = json.loads(argv[0])
    try:
        import foxglove
    except ImportError:
        print("error: foxglove-sdk is not installed: pip install 'friction-drive[foxglove]'", flush=True)
        return 2
    context = foxglove.Context()
    try:
        server = foxglove.start_server(
            name="friction-drive",
            host=spec["host"],
            port=spec["port"],
            context=context,
            message_backlog_size=spec["backlog"],
        )
    except RuntimeError as exc:  # the SDK's FoxgloveError: a port in use, a host not ours
        print(f"error: {str(exc).split(': ', 1)[-1]}", flush=True)
        return 2
    spec["port_bound"] = server.port
    if spec["idle"]:
        yield_the_cpu()
    publish(spec, context, foxglove.Channel)
    server.stop()
    return 0


def yield_the_cpu() -> None:
    """Every thread of this process (the server's among them) under SCHED_IDLE, once it
    serves: it then runs only on a core nothing else wants, so the run's process and the
    drives' take the CPU first (measured on two cores: nice 19 left the receive-to-send
    p99 1.6x, SCHED_IDLE 1.01x; docs/foxglove.md).  Started at the normal priority: on a
    busy machine it would not even get to say that it serves."""
    with contextlib.suppress(OSError, AttributeError):
        for tid in os.listdir("/proc/self/task"):
            os.setpriority(os.PRIO_PROCESS, int(tid), NICE)
            os.sched_setscheduler(int(tid), os.SCHED_IDLE, os.sched_param(0))


def publish(spec: dict[str, Any], context: Any, channel: Any) -> None:
    """Every 10 ms, what the run wrote since, to the server's channels; until stdin closes."""
    from drive.runtime.channels import AxisSpec, Channels
    from drive.runtime.mcap_log import FRAME_SCHEMA, FRAME_TOPIC, frame_json, ns
    from drive.runtime.rings import (
        FRAMES,
        ROWS,
        Block,
        Faults,
        FrameRing,
        Ring,
        faults_bytes,
        frames_bytes,
        ring_bytes,
        row_width,
    )

    block = Block(spec["size"], fd=spec["fd"])
    offset = block.take(8).cast("q")  # the same order as the run took them (live.LiveView)
    terms: list[int] = spec["terms"]
    rows = Ring(row_width(terms), ROWS, block.take(ring_bytes(row_width(terms), ROWS)))
    faults = Faults(len(terms), block.take(faults_bytes(len(terms))))
    frames = FrameRing(block.take(frames_bytes(FRAMES)))
    channels = Channels([AxisSpec(n, tuple(t)) for n, t in spec["axes"]], spec["dt"], 0, faults.get)
    topics = {
        topic: channel(topic, schema=schema, message_encoding="json", context=context)
        for topic, schema in {FRAME_TOPIC: FRAME_SCHEMA, **channels.schemas()}.items()
    }
    print(f"serving ws://{spec['host']}:{spec['port_bound']}", flush=True)
    done = threading.Event()

    def wait_for_eof() -> None:
        sys.stdin.read()
        done.set()

    threading.Thread(target=wait_for_eof, daemon=True).start()
    seen_rows, seen_frames = rows.head, frames.head
    while True:
        ended = done.wait(PERIOD_S)
        channels.offset = int(offset[0])
        seen_rows, _, new = rows.since(seen_rows)
        for row in new:
            for topic, t, data in channels.messages(row):
                topics[topic].log(data, log_time=t)
        seen_frames, _, msgs = frames.since(seen_frames)
        for msg in msgs:
            topics[FRAME_TOPIC].log(frame_json(msg), log_time=ns(msg.timestamp))
        if new:
            for topic, t, data in channels.again(int(new[-1][0]) + channels.offset):
                topics[topic].log(data, log_time=t)
        if ended:
            return


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
