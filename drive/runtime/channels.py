"""The run's decoded channels: what each tick leaves, as MCAP and Foxglove show it.

The tick copies its numbers into :class:`TickRing`, a ring of rows of C doubles made once
(the tick allocates nothing for it), and goes on; a reader on another thread takes the
rows since it last looked (:meth:`TickRing.since`) and turns them into JSON messages
(:class:`Channels`).  A reader that falls a whole ring behind loses the oldest rows, and
counts them: the tick never waits for it.

Topics, each with a JSON Schema (:meth:`Channels.schemas`):

- ``/axis/<name>``: each answered tick of that axis: its drive sample and time, position,
  reference, tracking error, command, the applied torque the drive last reported, the
  observer's speed and friction estimates, the excitation, and the position terms'
  estimates where the controller has them;
- ``/axis/<name>/state``: the drive's state and fault, each time they change;
- ``/loop``: each tick's timing: compute and receive-to-send time, lateness, overruns.
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from drive.protocol.states import DriveState

if TYPE_CHECKING:
    from drive.runtime.axis import Axis
    from drive.runtime.loop import ControlLoop

LOOP_TOPIC = "/loop"
STATE_EVERY_NS = 1_000_000_000  # the state is published again this often, changed or not
ROWS = 4096  # ticks the ring holds: 4 s at 1 kHz, far more than a reader's pause
STATES = list(DriveState)

# each axis's part of a row, then its terms' estimates
AXIS_COLUMNS = (
    "sample", "position", "reference", "error", "command", "applied",
    "speed", "theta1", "theta2", "excitation", "state",
)  # fmt: skip
LOOP_COLUMNS = ("t_in", "tick", "compute", "latency", "late", "overruns", "stalls")

Message = tuple[str, int, bytes]  # topic, log time (wall-clock ns), JSON

_NUMBER = {"type": "number"}
_MAYBE = {"type": ["number", "null"]}


def axis_topic(name: str) -> str:
    return f"/axis/{name}"


class TickRing:
    """Rows of what each tick left, in fixed memory; one writer (the tick), readers with
    their own place (:meth:`since`)."""

    def __init__(self, axes: list[Axis], rows: int = ROWS) -> None:
        self.axes = axes
        self.rows = rows
        self.terms = [len(a.ctrl.terms.estimates) if a.ctrl.terms is not None else 0 for a in axes]
        self.width = len(LOOP_COLUMNS) + sum(len(AXIS_COLUMNS) + n for n in self.terms)
        self.data = array("d", bytes(8 * self.width * rows))
        self.head = 0  # rows written

    def add(self, loop: ControlLoop, t_in: int, compute: int, latency: int, late: int) -> None:
        """The tick's row (called at its end, after the commands went out)."""
        d = self.data
        i = (self.head % self.rows) * self.width
        st = loop.stats
        d[i] = t_in
        d[i + 1] = st.ticks
        d[i + 2] = compute
        d[i + 3] = latency
        d[i + 4] = late
        d[i + 5] = st.overruns
        d[i + 6] = st.stalls
        i += 7
        for axis in self.axes:
            ctrl = axis.ctrl
            obs = ctrl.observer
            d[i] = axis.answered if axis.answered is not None else -1
            d[i + 1] = ctrl.position
            d[i + 2] = ctrl.r
            d[i + 3] = ctrl.r - ctrl.position
            d[i + 4] = ctrl.torque
            d[i + 5] = axis.applied
            d[i + 6] = obs.x2hat
            d[i + 7] = obs.theta1_hat
            d[i + 8] = obs.theta2_hat
            d[i + 9] = ctrl.excitation.level
            d[i + 10] = STATES.index(axis.state) if axis.state is not None else -1
            i += 11
            terms = ctrl.terms
            if terms is not None:
                for value in terms.estimates:
                    d[i] = value
                    i += 1
        self.head += 1

    def since(self, seen: int) -> tuple[int, int, list[list[float]]]:
        """The rows written after the first ``seen``: (the new ``seen``, rows lost because
        the writer went round the ring meanwhile, the rows)."""
        head = self.head
        first = max(seen, head - self.rows + 1)  # one row of slack: the one being written
        w = self.width
        out = []
        for n in range(first, head):
            i = (n % self.rows) * w
            out.append(self.data[i : i + w].tolist())
        # rows the writer reached again while they were copied are not trusted
        overwritten = self.head - self.rows + 1 - first
        if overwritten > 0:
            out = out[overwritten:]
            first += overwritten
        return head, first - seen, out


def _json(value: float) -> str:
    """A number as JSON: NaN and infinities, which JSON has not, as null."""
    return repr(value) if math.isfinite(value) else "null"


class Channels:
    """Rows of a :class:`TickRing` as JSON messages: ``(topic, log time ns, data)``."""

    def __init__(self, ring: TickRing, dt: float, wall_offset_ns: int) -> None:
        """``wall_offset_ns``: what turns the loop clock's ns into wall-clock ns (log times
        on the frames' clock)."""
        self.ring = ring
        self.dt = dt
        self.offset = wall_offset_ns
        self.axes = [
            (a, axis_topic(a.name), n, self._term_names(a))
            for a, n in zip(ring.axes, ring.terms, strict=True)
        ]
        self._state: dict[str, int] = {}
        self._said_at: dict[str, int] = {}  # when each topic's state was last published

    @staticmethod
    def _term_names(axis: Axis) -> list[str]:
        config = axis.ctrl.config.terms
        return config.names() if config is not None and axis.ctrl.terms is not None else []

    def schemas(self) -> dict[str, dict[str, Any]]:
        """Each topic's JSON Schema."""
        out: dict[str, dict[str, Any]] = {}
        for axis, topic, _, names in self.axes:
            props: dict[str, Any] = {
                "sample": {"type": "integer", "description": "the drive sample this command answered"},
                "time": {**_NUMBER, "description": "s, the drive's time: sample * dt"},
                "position": {**_NUMBER, "description": "rad, the encoder's"},
                "reference": {**_NUMBER, "description": "rad"},
                "error": {**_NUMBER, "description": "rad, reference - position"},
                "command": {**_NUMBER, "description": "N m, as sent"},
                "applied": {
                    **_MAYBE,
                    "description": "N m, as the drive last reported it (null: it does not)",
                },
                "speed": {**_NUMBER, "description": "rad/s, the observer's estimate"},
                "theta1": {**_NUMBER, "description": "viscous friction over inertia, 1/s"},
                "theta2": {**_NUMBER, "description": "Coulomb friction over inertia, rad/s^2"},
                "excitation": {**_NUMBER, "description": "the regressor's recent energy"},
            }
            if names:
                props["terms"] = {
                    "type": "object",
                    "description": "the position terms' estimates, per unit inertia (rad/s^2)",
                    "properties": {n: _NUMBER for n in names},
                    "required": names,
                }
            out[topic] = {
                "title": "drive.Axis",
                "description": f"axis {axis.name}, each answered tick",
                "type": "object",
                "properties": props,
                "required": [k for k in props if k != "terms"] + (["terms"] if names else []),
            }
            out[f"{topic}/state"] = {
                "title": "drive.AxisState",
                "description": f"axis {axis.name}'s drive state, at each change",
                "type": "object",
                "properties": {
                    "state": {"type": "string", "enum": [s.value for s in STATES] + ["unknown"]},
                    "fault": {"type": "string"},
                    "sample": {"type": "integer"},
                },
                "required": ["state", "fault", "sample"],
            }
        out[LOOP_TOPIC] = {
            "title": "drive.LoopTiming",
            "description": "each tick's timing, on the host's clock",
            "type": "object",
            "properties": {
                "tick": {"type": "integer"},
                "compute_us": {**_NUMBER, "description": "from taking the position to the command encoded"},
                "latency_us": {**_NUMBER, "description": "from the position's arrival to the command sent"},
                "late_us": {**_NUMBER, "description": "how late the wake-up was"},
                "overruns": {"type": "integer", "description": "ticks so far that took over a period"},
                "stalls": {"type": "integer", "description": "wake-ups so far late by a stall of the host"},
            },
            "required": ["tick", "compute_us", "latency_us", "late_us", "overruns", "stalls"],
        }
        return out

    def messages(self, row: list[float]) -> Iterator[Message]:
        t = int(row[0]) + self.offset
        yield (
            LOOP_TOPIC,
            t,
            (
                f'{{"tick":{int(row[1])},"compute_us":{row[2] * 1e-3!r},"latency_us":{row[3] * 1e-3!r},'
                f'"late_us":{row[4] * 1e-3!r},"overruns":{int(row[5])},"stalls":{int(row[6])}}}'
            ).encode(),
        )
        i = len(LOOP_COLUMNS)
        for axis, topic, n, names in self.axes:
            a = row[i : i + len(AXIS_COLUMNS)]
            sample = int(a[0])
            if sample >= 0:
                text = (
                    f'{{"sample":{sample},"time":{sample * self.dt!r},"position":{_json(a[1])},'
                    f'"reference":{_json(a[2])},"error":{_json(a[3])},"command":{_json(a[4])},'
                    f'"applied":{_json(a[5])},"speed":{_json(a[6])},"theta1":{_json(a[7])},'
                    f'"theta2":{_json(a[8])},"excitation":{_json(a[9])}'
                )
                if n:
                    values = row[i + len(AXIS_COLUMNS) : i + len(AXIS_COLUMNS) + n]
                    text += (
                        ',"terms":{'
                        + ",".join(f'"{k}":{_json(v)}' for k, v in zip(names, values, strict=True))
                        + "}"
                    )
                yield topic, t, (text + "}").encode()
            changed = self._changed(axis, topic, int(a[10]), sample, t)
            if changed is not None:
                yield changed
            i += len(AXIS_COLUMNS) + n

    def states(self, t: int) -> Iterator[Message]:
        """The axes' states where they changed since the last row (between runs of ticks:
        the start-up, the stop), and again each second (a live view that joins late sees
        them), at wall-clock ``t`` ns."""
        for axis, topic, _, _ in self.axes:
            code = STATES.index(axis.state) if axis.state is not None else -1
            sample = axis.sample if axis.sample is not None else 0
            again = t - self._said_at.get(topic, t) >= STATE_EVERY_NS
            changed = self._changed(axis, topic, code, sample, t, again)
            if changed is not None:
                yield changed

    def _changed(
        self, axis: Axis, topic: str, code: int, sample: int, t: int, again: bool = False
    ) -> Message | None:
        if self._state.get(topic) == code and not again:
            return None
        self._state[topic] = code
        self._said_at[topic] = t
        said = STATES[code].value if code >= 0 else "unknown"
        body = {"state": said, "fault": str(axis.fault or ""), "sample": max(sample, 0)}
        return f"{topic}/state", t, json.dumps(body).encode()
