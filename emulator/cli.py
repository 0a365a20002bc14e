"""``emulator`` command line: the offline closed loop (``simulate``) and the drive node."""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drive.base.cliargs import program
from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum
from drive.core.laws import TrackingGains
from drive.core.observer import ObserverParams
from drive.errors import DriveError
from drive.settings.emulator import EmulatorSettings
from drive.settings.loader import merged
from drive.settings.options import add_set_argument, assignments, bounded, choices_of
from emulator.bus.apart import DrivesApart, run_threads
from emulator.drives.node import DriveNode
from emulator.offline.simulate import Scenario, simulate

if TYPE_CHECKING:
    import threading

    from drive.protocol.codec import Codec
    from emulator.bus.hub import Hub


def _ref_param(text: str) -> tuple[str, float]:
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        number_ = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{key}: expected a number, got {value!r}") from None
    if not math.isfinite(number_):
        raise argparse.ArgumentTypeError(f"{key}: expected a finite number, got {value!r}")
    return key.strip().replace("-", "_"), number_


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments that define a closed-loop scenario (shared by ``simulate`` and scripts),
    each bounded as the settings key it stands for."""
    from drive.settings.controller import ControllerSettings as C
    from drive.settings.controller import ReferenceSettings
    from drive.settings.emulator import EmulatorSettings as E

    p.add_argument(
        "--config", help="emulator settings whose motor to play (plant, inertia, friction, mechanics)"
    )
    add_set_argument(
        p, "the emulator's settings (the motor: --set inertia=0.001, --set mechanics.direction=-1)"
    )
    p.add_argument("--plant", choices=choices_of(E, "plant"), help="default: the settings', else lugre")
    p.add_argument("--reference", choices=choices_of(ReferenceSettings, "type"), default="chirp")
    p.add_argument(
        "--ref",
        action="append",
        type=_ref_param,
        default=[],
        metavar="KEY=VALUE",
        help="reference parameter, e.g. --ref slope=0.1 (see drive.core.reference)",
    )
    p.add_argument("--duration", type=bounded(E, "duration_s"), default=150.0, help="seconds (default 150)")
    p.add_argument(
        "--rate", type=bounded(E, "rate_hz"), default=1000.0, help="loop rate in Hz (default 1000)"
    )
    p.add_argument("--k1", type=bounded(C, "k1"), default=1.0, help="observer gain (default 1)")
    p.add_argument("--vartheta", type=bounded(C, "vartheta"), default=100.0, help="tanh slope (default 100)")
    p.add_argument("--alpha1", type=bounded(C, "alpha1"), default=100.0)
    p.add_argument("--alpha2", type=bounded(C, "alpha2"), default=100.0)
    p.add_argument(
        "--poles",
        type=bounded(C, "poles"),
        nargs=2,
        metavar=("P1", "P2"),
        help="real closed-loop poles instead of --alpha1/--alpha2, e.g. --poles -10 -98",
    )
    p.add_argument(
        "--inertia",
        type=bounded(C, "inertia"),
        default=1.0,
        help="the controller's J in kg m^2 (default 1; the plant's: --set inertia=J)",
    )
    p.add_argument("--torque-limit", type=bounded(C, "torque_limit"), default=100.0, help="N m (default 100)")
    p.add_argument(
        "--encoder-bits", type=bounded(E, "encoder_bits"), metavar="1..31", help="counts per rev = 2**N"
    )
    p.add_argument(
        "--initial",
        choices=choices_of(C, "initial"),
        default="paper",
        help="paper: integral states zero; estimates: start from zero estimates",
    )
    p.add_argument(
        "--x1-0", type=bounded(E, "initial_position"), help="initial position (default: the settings', 0.1)"
    )
    p.add_argument(
        "--x2-0", type=bounded(E, "initial_velocity"), help="initial speed (default: the settings', 0.5)"
    )
    p.add_argument(
        "--theta2-bound",
        type=bounded(C, "theta2_bound"),
        default=1.5,
        help="hydraulic: upper bound of theta2",
    )
    p.add_argument(
        "--law",
        choices=choices_of(C, "law"),
        default="sampled",
        help="sampled: eq. (22) at the middle of the held sample (default); paper: at the sample",
    )
    p.add_argument(
        "--count-cell",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --encoder-bits: hold the observer's position within the inner half of each "
        "count's cell (default; docs/sampled-law.md); --no-count-cell: count centres as exact",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario the arguments describe; the motor from ``--config`` and ``--set``."""
    from drive.settings.emulator import load_emulator_settings

    model = load_emulator_settings(args.config, assignments(args.assignments))
    plant = args.plant or model.plant
    gains = TrackingGains.from_poles(*args.poles) if args.poles else TrackingGains(args.alpha1, args.alpha2)
    controller = ControllerConfig(
        dt=1.0 / args.rate,
        observer=ObserverParams(k1=args.k1, vartheta=args.vartheta),
        gains=gains,
        inertia=args.inertia,
        torque_limit=args.torque_limit,
        initial=args.initial,
        hydraulic=model.hydraulic.coefficients if plant == "hydraulic" else None,
        theta2_bound=args.theta2_bound,
        law=args.law,
        position_quantum=quantum(args.encoder_bits) if args.encoder_bits and args.count_cell else None,
    )
    return Scenario(
        plant=plant,
        reference=args.reference,
        reference_params=dict(args.ref),
        duration=args.duration,
        controller=controller,
        encoder_bits=args.encoder_bits,
        x1_0=model.initial_position if args.x1_0 is None else args.x1_0,
        x2_0=model.initial_velocity if args.x2_0 is None else args.x2_0,
        model=model,
    )


def _simulate(args: argparse.Namespace) -> int:
    result = simulate(scenario_from_args(args))
    summary = result.summary()
    if args.out is not None:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out / "series.npz", allow_pickle=False, **result.series)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        summary["out"] = str(out)
        try:
            from emulator.plots import plot_run

            plot_run(result.series, out, f"{args.plant}, {args.reference}, k1 = {args.k1:g}")
        except ImportError as exc:
            print(f"note: {exc}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:>20}: {value:.6g}" if isinstance(value, float) else f"{key:>20}: {value}")
    return 0


def _run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from drive.base.cliargs import bus_arguments
    from drive.base.realtime import RealtimeSetup
    from drive.errors import ConfigError
    from drive.settings.emulator import load_emulator_settings
    from drive.settings.yamlfile import load_yaml
    from emulator.bus.several import bus_settings, run_several

    overrides: dict[str, object] = {}
    if args.mode:
        overrides["mode"] = args.mode
    if args.duration is not None:
        overrides["duration_s"] = args.duration
    overrides = merged(overrides, assignments(args.assignments))
    several = None
    data = load_yaml(args.config) if args.config is not None else None  # read once, looked at twice
    if data is not None and "buses" in data:
        if bus_arguments(args):
            raise ConfigError(f"{args.config}: buses: each names its own bus; -i/-c/-b are for one")
        several = bus_settings(args.config, data, overrides)
    else:
        settings = load_emulator_settings(args.config, overrides, bus_arguments(args), data)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    if args.exit_with_parent:  # the parent holds our stdin: its end, however it dies, is ours
        # Ctrl-C at a terminal, a hang-up, and timeout(1) or systemd stopping a unit signal
        # the whole process group: the parent's safe stop needs the drive to take its zero
        # torque and Disable, and to answer, so the parent ends us, by closing our stdin
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)

        def watch_parent() -> None:
            sys.stdin.read()
            stop.set()

        threading.Thread(target=watch_parent, daemon=True).start()
    if several is not None:  # a process per bus, each this command on one bus
        return run_several(args.config, several, stop)
    codec = settings.codec
    run = _run_served if settings.serve is not None else _run_on_bus
    # what is loaded now (DBC, dictionaries, plants) is never garbage: a full collection
    # that walked it would stop the drive for tens of ms; cycles made later are still freed
    gc.collect()
    gc.freeze()
    r = settings.realtime  # entered before any thread starts: each inherits the policy
    with RealtimeSetup(False, r.fifo_priority, r.cpu, r.timer_slack_ns, r.lock_memory) as rt:
        for note in rt.notes:
            print(f"emulator: note: {note}", file=sys.stderr)
        results, extra = run(settings, codec, stop)
    result = (
        results[0]
        if len(results) == 1
        else {
            "watchdog_faults": sum(int(r.get("watchdog_faults", 0)) for r in results),
            "axes": {f"node{r['node_id']}": r for r in results},
        }
    )
    result.update(extra)
    for node in results:
        if node.get("max_late_ms", 0.0) * 1e-3 * settings.rate_hz >= settings.watchdog_samples:
            print(
                f"emulator: note: node {node.get('node_id', settings.node_id)} ran up to "
                f"{node['max_late_ms']:g} ms behind its clock "
                f"({node['late_samples']} samples more than a period late): this host held it up, as a "
                "drive's own timer is not, and its watchdog counted those samples",
                file=sys.stderr,
            )
    print("emulator: " + json.dumps(result), flush=True)
    return 0


def _say_nodes(settings: EmulatorSettings, per_axis: list[EmulatorSettings]) -> None:
    for s in per_axis:
        where = f"node {s.node_id}, " if settings.axes else ""
        print(f"emulator: {where}{s.plant} plant, {s.mode}, {s.rate_hz:g} Hz", flush=True)


def _run_on_bus(
    settings: EmulatorSettings, codec: Codec, stop: threading.Event
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The drives on the configured bus (SocketCAN, say), one handle each: each sees every frame."""
    import can

    from drive.base.bus import open_bus

    per_axis = settings.per_axis()
    buses: list[can.BusABC] = []
    try:
        config = dict(settings.bus)
        if config.get("interface") == "virtual":  # frames keep the drive's stamps (DriveNode)
            config.setdefault("preserve_timestamps", True)
        for _ in per_axis:
            buses.append(open_bus(config))
        nodes = [DriveNode(s, bus, codec, stop=stop) for s, bus in zip(per_axis, buses, strict=True)]
        _say_nodes(settings, per_axis)
        results = run_threads(nodes, stop)
    finally:
        for bus in buses:
            bus.shutdown()
    return [{"node_id": n.settings.node_id, **r} for n, r in zip(nodes, results, strict=True)], {}


def _run_served(
    settings: EmulatorSettings, codec: Codec, stop: threading.Event
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The drives on the emulator's own bus, served to other processes over socketcand: in
    real time in a process of their own (``serve.drive_process``), else on this one's threads
    (in lockstep, answered on the server's thread)."""
    from emulator.bus.hub import Hub
    from emulator.bus.link import attach
    from emulator.bus.remote import RemoteClient
    from emulator.bus.server import Client, SocketcandServer

    serve = settings.serve
    assert serve is not None
    hub = Hub(serve.bitrate, serve.tx_queue, data_bitrate=serve.data_bitrate)  # the server's loop runs it
    server = SocketcandServer(  # listening from here: a port in use is said before anything else
        hub,
        serve.host,
        serve.port,
        serve.channel,
        serve.max_clients,
        serve.queue_bytes,
        serve.handshake_s,
        client_class={"socketcand": Client, "remote": RemoteClient}[serve.protocol],
    )
    per_axis = settings.per_axis()
    apart = serve.drive_process and settings.mode == "realtime"
    nodes = [] if apart else _nodes_on_hub(per_axis, hub, codec, stop)
    links = [attach(server, f"drive {s.node_id}") for s in per_axis] if apart else []
    if serve.allow_remote:
        print(
            f"emulator: warning: serving on {serve.host}: any host that reaches it can command "
            "torque on this bus, unauthenticated",
            file=sys.stderr,
        )
    server.start()
    drives: DrivesApart | None = None
    try:
        if apart:
            drives = DrivesApart(per_axis, links, stop)
            drives.wait_ready()
        print(f"emulator: serving {server.url}", flush=True)
        _say_nodes(settings, per_axis)
        if drives is not None:
            while not stop.wait(0.25):  # woken by a signal, the parent's end or the drives'
                pass
            results = drives.finish()
        elif all(n.lockstep for n in nodes):
            while not stop.wait(0.25):  # woken by a signal, the parent's end or the duration
                pass
            results = [n.report() for n in nodes]
        else:
            results = run_threads(nodes, stop)
    finally:
        if drives is not None:
            drives.finish()
        server.close()
        for n in nodes:
            n.bus.shutdown()
    return [{"node_id": s.node_id, **r} for s, r in zip(per_axis, results, strict=True)], {
        "server": server.report(),
        "bus": hub.report(),
    }


def _nodes_on_hub(
    per_axis: list[EmulatorSettings], hub: Hub, codec: Codec, stop: threading.Event
) -> list[DriveNode]:
    """The drives in this process: in lockstep each answered on the server's thread, in real
    time each paced by its own thread, reading a queue."""
    from emulator.bus.hub import LockstepMember, NodePort

    nodes = []
    for s in per_axis:
        member = LockstepMember(hub, stop, f"drive {s.node_id}")
        node = DriveNode(s, member.port, codec, stop=stop)
        if node.lockstep:  # answered on the server's thread
            member.attach(node)
        else:  # paced by its own thread, reading a queue
            member.port.shutdown()
            node.bus = NodePort(hub, f"drive {s.node_id}")
        nodes.append(node)
    return nodes


def build_parser() -> argparse.ArgumentParser:
    import can.cli

    parser, sub = program(
        "emulator",
        "The drive and its friction plant: on a CAN bus or served to other processes (run), "
        "or in a closed loop offline (simulate).",
        "Each command's options: emulator COMMAND --help.",
    )
    sim = sub.add_parser("simulate", help="offline closed loop in simulated time")
    add_scenario_arguments(sim)
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sim.add_argument("--out", help="folder for series.npz, summary.json and plots")
    sim.set_defaults(func=_simulate)
    run = sub.add_parser("run", help="the drive node on a CAN bus")
    run.add_argument("--config", help="emulator YAML file (see drive/settings/emulator.py)")
    run.add_argument("--mode", choices=choices_of(EmulatorSettings, "mode"), help="override the file's mode")
    run.add_argument(
        "--duration",
        type=bounded(EmulatorSettings, "duration_s"),
        help="stop after this many seconds of plant time",
    )
    add_set_argument(run, "the emulator's settings")
    run.add_argument(
        "--exit-with-parent", action="store_true", help="exit when standard input closes (the parent died)"
    )
    can.cli.add_bus_arguments(run)
    run.set_defaults(func=_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except (ValueError, ImportError) as exc:
        print(f"emulator: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, DriveError) as exc:  # a bus that cannot open, a port taken, a bus fault
        print(f"emulator: error: {exc}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
