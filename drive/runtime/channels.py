"""The run's decoded channels: what each tick leaves, as MCAP and Foxglove show it.

:class:`Channels` turns the rows of a :class:`~drive.runtime.rings.TickRing` into JSON
messages, each topic with its JSON Schema (:meth:`Channels.schemas`):

- ``/axis/<name>``: each answered tick of that axis: its drive sample and time, position,
  reference, tracking error, command, the applied torque the drive last reported, the
  observer's speed and friction estimates, the excitation, and the position terms'
  estimates where the controller has them;
- ``/axis/<name>/state``: the drive's state and fault, each time they change (and each
  second, for a view that joins late);
- ``/loop``: each tick's timing: compute and receive-to-send time, lateness, overruns.

It knows the axes by :class:`AxisSpec` alone, so the live view's own process, which has
no axis, encodes the same messages from the same rows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from drive.runtime.rings import AXIS_COLUMNS, FINAL, LOOP_COLUMNS, STATES

if TYPE_CHECKING:
    from drive.runtime.axis import Axis

LOOP_TOPIC = "/loop"
STATE_EVERY_NS = 1_000_000_000  # the state is published again this often, changed or not


@dataclass(frozen=True)
class AxisSpec:
    """What the channels know of an axis: its name and its position terms' names."""

    name: str
    terms: tuple[str, ...] = ()

    @staticmethod
    def of(axis: Axis) -> AxisSpec:
        config = axis.ctrl.config.terms
        names = config.names() if config is not None and axis.ctrl.terms is not None else []
        return AxisSpec(axis.name, tuple(names))


Message = tuple[str, int, bytes]  # topic, log time (wall-clock ns), JSON

_NUMBER = {"type": "number"}
_MAYBE = {"type": ["number", "null"]}


def axis_topic(name: str) -> str:
    return f"/axis/{name}"


def _json(value: float) -> str:
    """A number as JSON: NaN and infinities, which JSON has not, as null."""
    return repr(value) if math.isfinite(value) else "null"


class Channels:
    """Rows of a :class:`~drive.runtime.rings.TickRing` as JSON messages: ``(topic, log
    time ns, data)``; ``fault``: an axis's (by index) last fault text."""

    def __init__(
        self, axes: list[AxisSpec], dt: float, wall_offset_ns: int, fault: Callable[[int], str]
    ) -> None:
        """``wall_offset_ns``: what turns the loop clock's ns into wall-clock ns (log times
        on the frames' clock)."""
        self.dt = dt
        self.offset = wall_offset_ns
        self.fault = fault
        self.axes = [(a, axis_topic(a.name), len(a.terms), list(a.terms)) for a in axes]
        self._state: dict[str, tuple[int, int, str]] = {}  # each state topic's last (code, sample, fault)
        self._said_at: dict[str, int] = {}  # when each was last published

    def schemas(self) -> dict[str, dict[str, Any]]:
        """Each topic's JSON Schema."""
        out: dict[str, dict[str, Any]] = {}
        for spec, topic, _, names in self.axes:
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
                "description": f"axis {spec.name}, each answered tick",
                "type": "object",
                "properties": props,
                "required": [k for k in props if k != "terms"] + (["terms"] if names else []),
            }
            out[f"{topic}/state"] = {
                "title": "drive.AxisState",
                "description": f"axis {spec.name}'s drive state, at each change",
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
        """The messages of one row: the loop's and each answering axis's, and each state
        that changed (a final row has the states alone)."""
        t = int(row[0]) + self.offset
        if row[1] != FINAL:
            yield (
                LOOP_TOPIC,
                t,
                (
                    f'{{"tick":{int(row[1])},"compute_us":{row[2] * 1e-3!r},"latency_us":{row[3] * 1e-3!r},'
                    f'"late_us":{row[4] * 1e-3!r},"overruns":{int(row[5])},"stalls":{int(row[6])}}}'
                ).encode(),
            )
        i = len(LOOP_COLUMNS)
        for k, (_, topic, n, names) in enumerate(self.axes):
            a = row[i : i + len(AXIS_COLUMNS)]
            sample = int(a[0])
            if sample >= 0:
                yield (
                    topic,
                    t,
                    self._axis(sample, a, row[i + len(AXIS_COLUMNS) : i + len(AXIS_COLUMNS) + n], names),
                )
            code = int(a[10])
            last = self._state.get(topic)
            if last is None or last[0] != code:
                fault = self.fault(k)
                self._state[topic] = (code, max(sample, 0) if last is None or sample >= 0 else last[1], fault)
                yield self._said(topic, t)
            i += len(AXIS_COLUMNS) + n

    def _axis(self, sample: int, a: list[float], terms: list[float], names: list[str]) -> bytes:
        text = (
            f'{{"sample":{sample},"time":{sample * self.dt!r},"position":{_json(a[1])},'
            f'"reference":{_json(a[2])},"error":{_json(a[3])},"command":{_json(a[4])},'
            f'"applied":{_json(a[5])},"speed":{_json(a[6])},"theta1":{_json(a[7])},'
            f'"theta2":{_json(a[8])},"excitation":{_json(a[9])}'
        )
        if names:
            text += (
                ',"terms":{' + ",".join(f'"{k}":{_json(v)}' for k, v in zip(names, terms, strict=True)) + "}"
            )
        return (text + "}").encode()

    def again(self, t: int) -> Iterator[Message]:
        """Each state once more where a second passed since it was said (a live view that
        joins late sees it), at wall-clock ``t`` ns."""
        for topic in list(self._state):
            if t - self._said_at.get(topic, t) >= STATE_EVERY_NS:
                yield self._said(topic, t)

    def _said(self, topic: str, t: int) -> Message:
        code, sample, fault = self._state[topic]
        self._said_at[topic] = t
        said = STATES[code].value if code >= 0 else "unknown"
        body = {"state": said, "fault": fault, "sample": sample}
        return f"{topic}/state", t, json.dumps(body).encode()
