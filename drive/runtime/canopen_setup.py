"""CiA 402 start-up by SDO, with python-canopen: each drive configured for the loop's PDOs.

Before the first SYNC, per node: pre-operational; the device type (is it a CiA 402
drive, is it there); RPDO1 and TPDO1 mapped as ``dbc/cia402_cst.dbc`` needs and
synchronous (written, or checked with ``cia402.pdo_mapping: check``); the SYNC period
0x1006 and the interpolation time period 0x60C2 from the loop's rate; 0x6060 = 10 and
0x6061 read back; the rated torque 0x6076 read; the position scaling checked against
0x608F; the producer heartbeat 0x1017 set and consumed; then NMT start.  The per-tick
path stays on the PDO frames: no SDO once the loop runs.

python-canopen talks through the loop's :class:`~drive.runtime.port.Port`, so the SDO
exchange is in the traffic log like every other frame; a thread hands it the received
frames while the set-up waits for answers.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import can

from drive.base.timesource import TimeSource
from drive.errors import BusFault, ConfigError, SafetyFault
from drive.protocol.profiles import cia402 as p
from drive.runtime.port import Port

if TYPE_CHECKING:
    from drive.runtime.lanes import Lane
    from drive.runtime.loop import ControlLoop
    from drive.settings.controller import DriveSettings

T = TypeVar("T")

# python-canopen logs each SDO it aborts on stderr; the set-up says what failed, in one line
logging.getLogger("canopen.sdo.client").setLevel(logging.CRITICAL)


MODE_POLL_NS = 20_000_000  # between two reads of 0x6061 (ros2_canopen's 20 ms)


class SetupError(SafetyFault):
    """A drive refused, or failed, the configuration the loop needs."""


def load_eds(path: str | Path, node_id: int) -> Any:
    """The object dictionary of ``path`` for ``node_id``, or a ConfigError naming the file."""
    canopen = p.import_canopen()
    try:
        return canopen.import_od(str(path), node_id)
    except Exception as exc:  # the EDS parser raises several types
        said = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"cia402.eds: {path}: not a readable EDS file: {said[:100]}") from None


class _PortBus:
    """What python-canopen sends through: the loop's port, which logs every frame."""

    def __init__(self, port: Port) -> None:
        self.port = port

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.port.send(msg.arbitration_id, bytes(msg.data))


@contextlib.contextmanager
def _network(port: Port) -> Iterator[Any]:
    """A python-canopen network on ``port``, fed by a thread until the block ends."""
    canopen = p.import_canopen()
    network = canopen.Network()
    network.bus = _PortBus(port)
    log, lock = port.log, threading.Lock()
    if log is not None:  # the writer is called from two threads while this lasts

        def locked(msg: can.Message) -> None:
            with lock:
                log(msg)

        port.log = locked
    stop = threading.Event()
    failure: list[BusFault | SafetyFault] = []

    def feed() -> None:
        while not stop.is_set():
            try:
                msg = port.recv(0.005)
            except (BusFault, SafetyFault) as exc:  # a dead bus, another sender on ours
                failure.append(exc)
                return
            if msg is not None and not msg.is_error_frame and not msg.is_extended_id:
                network.notify(msg.arbitration_id, bytes(msg.data), msg.timestamp)

    thread = threading.Thread(target=feed, name="canopen-setup", daemon=True)
    thread.start()
    try:
        yield network
    except SetupError:
        if failure:  # the bus died under the SDO exchange: say that, not the timeout
            raise failure[0] from None
        raise
    finally:
        stop.set()
        thread.join()
        port.log = log


def configure(loop: ControlLoop, settings: DriveSettings) -> None:
    """Configure and start every CiA 402 drive of ``loop``; a :class:`SetupError` names the
    node, the object and what was expected."""
    eds = settings.cia402.eds or p.CIA402_EDS
    canopen = p.import_canopen()
    for lane in loop.lanes:
        _configure(lane, settings, eds, canopen, loop.clock)


def _configure(lane: Lane, settings: DriveSettings, eds: Any, canopen: Any, clock: TimeSource) -> None:
    """Every CiA 402 drive of one bus, over a network of its own."""
    c = settings.cia402
    with _network(lane.port) as network:
        for axis in lane.axes:
            profile = axis.profile
            assert isinstance(profile, p.CiA402Profile)
            node = canopen.RemoteNode(profile.db.node_id, load_eds(eds, profile.db.node_id))
            node.sdo.RESPONSE_TIMEOUT = c.sdo_timeout_s
            network.add_node(node)
            _Node(node, profile, settings, clock).configure()
            try:
                profile.check_torque_limit(axis.ctrl.limit)
            except ConfigError as exc:
                raise SetupError(f"CiA 402 node {profile.db.node_id}: {exc}") from None


class _Node:
    def __init__(
        self, node: Any, profile: p.CiA402Profile, settings: DriveSettings, clock: TimeSource
    ) -> None:
        self.node = node
        self.clock = clock
        self.profile = profile
        self.settings = settings
        self.id = profile.db.node_id
        self.canopen = p.import_canopen()

    def _sdo(self, what: str, call: Callable[[], T]) -> T:
        try:
            return call()
        except self.canopen.SdoAbortedError as exc:
            raise SetupError(f"CiA 402 node {self.id}: {what}: the drive aborted the SDO ({exc})") from None
        except self.canopen.SdoCommunicationError as exc:
            raise SetupError(
                f"CiA 402 node {self.id}: {what}: no SDO answer ({exc}); is the drive on the bus, "
                "at this node id and bit rate?"
            ) from None
        except KeyError:  # python-canopen looks objects up in the EDS first
            raise SetupError(
                f"CiA 402 node {self.id}: {what}: the object is not in its EDS "
                "(cia402.eds: give the drive's own)"
            ) from None

    def read(self, index: int, subindex: int | None = None) -> int:
        def call() -> int:
            entry = self.node.sdo[index] if subindex is None else self.node.sdo[index][subindex]
            return int(entry.raw)

        where = f"0x{index:04X}" + ("" if subindex is None else f":{subindex:02X}")
        return self._sdo(f"reading {where}", call)

    def write(self, index: int, value: int, subindex: int | None = None) -> None:
        def call() -> None:
            entry = self.node.sdo[index] if subindex is None else self.node.sdo[index][subindex]
            entry.raw = value

        where = f"0x{index:04X}" + ("" if subindex is None else f":{subindex:02X}")
        self._sdo(f"writing {value} to {where}", call)

    def has(self, index: int) -> bool:
        return index in self.node.object_dictionary

    def fail(self, text: str) -> SetupError:
        return SetupError(f"CiA 402 node {self.id}: {text}")

    def configure(self) -> None:
        self.node.nmt.state = "PRE-OPERATIONAL"  # PDO mappings change only here
        device = self.read(p.DEVICE_TYPE)
        if device & 0xFFFF != 402:
            raise self.fail(
                f"not a CiA 402 drive: 0x1000 (device type) reads 0x{device:08X}, expected profile 402"
            )
        self.map_pdos()
        self.set_timing()
        self.set_mode()
        self.read_scaling()
        self.set_heartbeat()
        self.node.nmt.state = "OPERATIONAL"

    # --- steps -------------------------------------------------------------------------

    def map_pdos(self) -> None:
        node, ids = self.node, self.profile.db.ids
        if 1 not in node.rpdo.map or 1 not in node.tpdo.map:
            objects = (
                p.RPDO1_COMMUNICATION,
                p.RPDO1_MAPPING_OBJECT,
                p.TPDO1_COMMUNICATION,
                p.TPDO1_MAPPING_OBJECT,
            )
            raise self.fail(
                "its EDS has no RPDO1 or TPDO1 (0x{:04X}/0x{:04X}, 0x{:04X}/0x{:04X})".format(*objects)
            )
        for index, _, _ in p.RPDO1_MAPPING + p.TPDO1_MAPPING:
            if not self.has(index):
                name = p.OBJECT_NAMES.get(index, "object")
                raise self.fail(f"its EDS has no 0x{index:04X} ({name}), which the loop's PDOs map")
        for name, pdo, mapping, cob_id in (
            ("RPDO1", node.rpdo[1], p.RPDO1_MAPPING, ids["RPDO1"]),
            ("TPDO1", node.tpdo[1], p.TPDO1_MAPPING, ids["TPDO1"]),
        ):
            self._sdo(f"reading the {name} parameters", pdo.read)
            if self._pdo_as_needed(pdo, mapping, cob_id):
                continue
            found = self._pdo_said(pdo)
            if self.settings.cia402.pdo_mapping == "check":
                raise self.fail(
                    f"{name} is {found}; the loop needs {p.describe_mapping(mapping)}, synchronous "
                    f"(transmission type {p.SYNCHRONOUS}), COB-ID 0x{cob_id:03X}: set cia402.pdo_mapping: "
                    "write, or map it with the vendor's tool"
                )
            pdo.clear()
            for index, subindex, bits in mapping:
                pdo.add_variable(index, subindex, bits)
            pdo.cob_id, pdo.trans_type, pdo.enabled = cob_id, p.SYNCHRONOUS, True
            self._sdo(f"writing the {name} mapping (it was {found})", pdo.save)
            self._sdo(f"reading the {name} mapping back", pdo.read)
            if not self._pdo_as_needed(pdo, mapping, cob_id):
                raise self.fail(f"{name} reads back as {self._pdo_said(pdo)} after the mapping was written")

    @staticmethod
    def _mapping(pdo: Any) -> tuple[tuple[int, int, int], ...]:
        return tuple((v.index, v.subindex, v.length) for v in pdo.map)

    def _pdo_as_needed(self, pdo: Any, mapping: tuple[tuple[int, int, int], ...], cob_id: int) -> bool:
        return bool(
            pdo.enabled
            and pdo.cob_id == cob_id
            and pdo.trans_type == p.SYNCHRONOUS
            and self._mapping(pdo) == mapping
        )

    def _pdo_said(self, pdo: Any) -> str:
        state = "enabled" if pdo.enabled else "disabled"
        return (
            f"{p.describe_mapping(self._mapping(pdo))}, transmission type {pdo.trans_type}, "
            f"COB-ID 0x{pdo.cob_id or 0:03X} {state}"
        )

    def set_timing(self) -> None:
        dt = self.settings.dt
        if not self.has(p.INTERPOLATION_PERIOD):
            raise self.fail("its EDS has no 0x60C2 (interpolation time period), which CST needs")
        entry = self.node.object_dictionary[p.INTERPOLATION_PERIOD][2]
        low = -9 if entry.min is None else int(entry.min)
        high = 0 if entry.max is None else int(entry.max)
        try:
            value, index = p.interpolation_period(dt, low, high, entry.default)
        except ConfigError as exc:
            raise self.fail(str(exc)) from None
        if self.has(p.COMMUNICATION_CYCLE):
            self.write(p.COMMUNICATION_CYCLE, round(dt * 1e6))
        if self.has(p.SYNC_WINDOW):  # the loop's RPDOs go out within it, after each SYNC
            self.write(p.SYNC_WINDOW, round(p.SYNC_WINDOW_SHARE * dt * 1e6))
        self.write(p.INTERPOLATION_PERIOD, value, 1)
        self.write(p.INTERPOLATION_PERIOD, index, 2)

    def set_mode(self) -> None:
        """0x6060 = 10, then 0x6061 polled every 20 ms until it shows it, for
        ``mode_switch_s`` (a drive takes its time: ros2_canopen waits 5 s)."""
        self.write(p.MODES_OF_OPERATION, p.CST)
        clock = self.clock
        deadline = clock.ns() + round(self.settings.cia402.mode_switch_s * 1e9)
        shown = self.read(p.MODES_DISPLAY)
        while shown != p.CST and clock.ns() < deadline:
            clock.sleep_until(min(deadline, clock.ns() + MODE_POLL_NS))
            shown = self.read(p.MODES_DISPLAY)
        if shown == p.CST:
            return
        supported = ""
        if self.has(p.SUPPORTED_MODES):
            modes = self.read(p.SUPPORTED_MODES)
            cst = "set" if modes & p.CST_SUPPORTED else "clear"
            supported = f"; 0x6502 (supported drive modes) reads 0x{modes:08X}, bit 9 (CST) {cst}"
        raise self.fail(
            f"it does not take cyclic synchronous torque: 0x6061 (modes of operation display) reads "
            f"{shown} after 0x6060 = {p.CST}{supported}"
        )

    def read_scaling(self) -> None:
        s = self.settings
        rated = self.read(p.RATED_TORQUE) / 1000.0  # mN m
        if not rated > 0:
            raise self.fail("0x6076 (motor rated torque) reads 0: the drive's torque scaling is not set")
        if s.rated_torque is not None and not math.isclose(rated, s.rated_torque, rel_tol=1e-3):
            raise self.fail(
                f"0x6076 (motor rated torque) reads {rated:g} N m, the settings say rated_torque: "
                f"{s.rated_torque:g}; remove rated_torque to use the drive's"
            )
        self.profile.set_rated(rated)
        if self.has(p.MAX_TORQUE):  # where the drive clips the target (statusword bit 12 clear)
            self.profile.max_torque = self.read(p.MAX_TORQUE) * self.profile.step
        self.read_limits()
        if self.has(p.GEAR_RATIO):  # some drives scale 0x6064 by it (SMC): the loop counts the encoder
            motor, shaft = self.read(p.GEAR_RATIO, 1), self.read(p.GEAR_RATIO, 2)
            if motor != shaft:
                raise self.fail(
                    f"0x6091 (gear ratio) reads {motor}:{shaft} motor to shaft revolutions; the loop "
                    "counts 0x6064 in encoder increments of the motor: set it to 1:1"
                )
        if self.has(p.ENCODER_RESOLUTION):
            increments = self.read(p.ENCODER_RESOLUTION, 1)
            revolutions = self.read(p.ENCODER_RESOLUTION, 2)
            expected = p.counts_per_revolution(s.encoder_bits)
            if revolutions <= 0 or increments != expected * revolutions:
                bits = math.log2(increments / revolutions) if revolutions > 0 and increments > 0 else math.nan
                hint = f"set encoder_bits: {bits:.0f}" if bits.is_integer() else "it is not a power of two"
                raise self.fail(
                    f"0x608F (position encoder resolution) reads {increments} increments per {revolutions} "
                    f"revolution(s), but encoder_bits: {s.encoder_bits} means {expected}: {hint}"
                )

    def read_limits(self) -> None:
        """0x607D, where the drive quick-stops in torque mode too (Danfoss, Novanta): the
        envelope's window must lie within it; 0x607E, where its EDS says it covers the
        torque (Mitsubishi MR-J5, SMC), is where a wrong direction is put right."""
        if self.has(p.POLARITY):
            od = self.node.object_dictionary[p.POLARITY]
            said = f"{od.name} {od.description}".strip()
            if "torque" in said.lower():
                self.profile.direction_fix = f"0x607E (polarity): its EDS says {said!r}"
        if not self.has(p.POSITION_LIMIT):
            return
        low, high = self.read(p.POSITION_LIMIT, 1), self.read(p.POSITION_LIMIT, 2)
        if low == high == 0:
            return
        q = self.profile.q
        self.profile.limits = (low * q, high * q)
        axes = self.settings.axis_list()
        index = next(i for i, a in enumerate(axes) if a.node_id == self.id)
        envelope = axes[index].controller.envelope
        key = "controller" if self.settings.axes is None else f"axes[{index}].controller"
        window = envelope.window
        inside = window is not None and low * q <= window[0] < window[1] <= high * q
        if not inside:
            said = "none is set" if window is None else f"it is {window}"
            raise self.fail(
                f"0x607D (software position limit) is [{low}, {high}] increments ([{low * q:.6g}, "
                f"{high * q:.6g}] rad), beyond which the drive quick-stops, in torque mode too: "
                f"set {key}.envelope.window within it ({said})"
            )

    def set_heartbeat(self) -> None:
        c = self.settings.cia402
        want = c.heartbeat_ms
        if self.read(p.HEARTBEAT_TIME) != want:
            self.write(p.HEARTBEAT_TIME, want)
        self.profile.monitor_heartbeat(want)
        if not c.heartbeat_consumer_ms:
            return
        if not self.has(p.HEARTBEAT_CONSUMER):
            raise self.fail(
                "its EDS has no 0x1016 (consumer heartbeat time), so it cannot watch the controller's "
                "heartbeat: set cia402.heartbeat_consumer_ms: 0, and its own SYNC or RPDO watch (0x6007)"
            )
        consumer = c.master_node_id << 16 | c.heartbeat_consumer_ms
        self.write(p.HEARTBEAT_CONSUMER, consumer, 1)
