"""``drive`` command line: ``run`` the controller node, ``demo`` it against the emulator."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drive.base.cliargs import OneLineParser, bus_arguments, number, program
from drive.errors import ConfigError, DriveError
from drive.runtime.stats import RunSummary
from drive.runtime.stop import Interrupted
from drive.settings.loader import merged
from drive.settings.options import add_set_argument, assignments, bounded, choices_of


def print_summary(summary: RunSummary, as_json: bool) -> None:
    """One line per field that the run has, in the record's order; or one JSON object."""
    fields = summary.as_dict()
    if as_json:
        print(json.dumps(fields))
        return
    width = max(len(k) for k in fields)
    for key, value in fields.items():
        if value is None or value == [] or value == {}:
            continue
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:>{width}}: {text}")


def finish(summary: RunSummary, as_json: bool) -> int:
    """Print the summary; exit code 1 if the run was stopped by a fault or a bus error."""
    print_summary(summary, as_json)
    if summary.error:
        # every stop says what became of its zero torque: delivered, or not and why
        fate = f"; {summary.zero_torque}" if summary.zero_torque else ""
        print(f"drive: error: {summary.error}{fate}", file=sys.stderr)
        return 1
    return 0


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT, SIGTERM, SIGHUP or SIGQUIT, so the loop ends with a safe
    stop; before the loop runs a drive, the signal ends the command at once."""
    from drive.runtime.stop import StopRequest

    return StopRequest().install()


def _run(args: argparse.Namespace) -> int:
    overrides: dict[str, Any] = {}
    if args.duration is not None:
        overrides["duration_s"] = args.duration
    if args.log is not None:
        overrides["log"] = {"file": args.log, "max_bytes": args.max_bytes}
    if args.foxglove is not None:
        overrides = merged(overrides, {"log": {"foxglove": args.foxglove}})
    overrides = merged(overrides, assignments(args.assignments))
    bus_overrides = bus_arguments(args)
    from drive.runtime.app import run_controller

    progress = not args.json and sys.stdout.isatty()
    return finish(
        run_controller(args.config, overrides, bus_overrides, stop_on_signals(), progress), args.json
    )


def _commission(args: argparse.Namespace) -> int:
    from drive.runtime.commission import commission

    found = commission(
        args.config,
        assignments(args.assignments),
        bus_arguments(args),
        args.torque_limit,
        (args.window[0], args.window[1]),
        Path(args.out),
        Path(args.log),
        stop_on_signals(),
        progress=not args.json and sys.stderr.isatty(),
    )
    fields = found.as_dict()
    if args.json:
        print(json.dumps(fields))
    else:
        width = max(len(k) for k in fields)
        for key, value in fields.items():
            if value is None or value == [] or (isinstance(value, float) and value != value):
                continue
            text = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"{key:>{width}}: {text}")
    if found.error:
        print(f"drive: error: {found.error}", file=sys.stderr)
        return 1
    return 0


def _demo(args: argparse.Namespace) -> int:
    from drive.demo import run_demo

    summary = run_demo(
        duration=args.duration,
        lockstep=args.lockstep,
        log_name=args.log,
        out=Path(args.out) if args.out else None,
        k1=args.k1,
        plant=args.plant,
        reference=args.reference,
        stop=stop_on_signals(),
        progress=not args.json and sys.stdout.isatty(),
        foxglove=args.foxglove,
    )
    return finish(summary, args.json)


def _tune(args: argparse.Namespace) -> int:
    from drive.tuning.tune import print_table, tune

    report = tune(
        Path(args.log),
        args.dbc,
        args.config,
        args.k1,
        args.vartheta,
        progress=not args.json,
        bandwidth=args.bandwidth,
        axis=args.axis,
        alpha1s=args.alpha1,
        alpha2s=args.alpha2,
    )
    if report["warning"]:
        print(f"drive: warning: {report['warning']}", file=sys.stderr)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "tune.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.json:
        print(json.dumps(report))
    else:
        print_table(report)
    return 0


def _clear_fault(args: argparse.Namespace) -> int:
    from drive.runtime.app import clear_drive_faults

    bus_overrides = bus_arguments(args)
    still = clear_drive_faults(args.config, assignments(args.assignments), bus_overrides)
    if still and not any(state for _, state in still):
        names = ", ".join(name for name, _ in still)
        print(f"drive: error: no drive answered the fault reset: {names}", file=sys.stderr)
        return 1
    if still:
        said = ", ".join(f"{name} ({f'reports {state}' if state else 'no answer'})" for name, state in still)
        print(f"drive: error: not cleared: {said}", file=sys.stderr)
        return 1
    print("drive: faults cleared; the drive reports Disabled")
    return 0


def _monitor(args: argparse.Namespace) -> int:
    from drive.runtime.app import watch_bus

    watch_bus(
        args.config,
        assignments(args.assignments),
        bus_arguments(args),
        args.seconds,
        args.every,
        args.log,
        args.axis,
    )
    return 0


def _report(args: argparse.Namespace) -> int:
    from drive.tuning.report import make_report

    notes: list[str] = []
    try:
        paths = make_report(Path(args.run_dir), args.dbc, args.axis, notes)
    except ImportError as exc:
        print(f"drive: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    for line in notes:
        print(f"drive: {line}")
    return 0


if TYPE_CHECKING:  # what add_subparsers returns: one parser per command
    Sub = argparse._SubParsersAction[OneLineParser]


def add_foxglove_argument(parser: argparse.ArgumentParser) -> None:
    from drive.settings.address import FOXGLOVE

    parser.add_argument(
        "--foxglove",
        nargs="?",
        const=FOXGLOVE,
        metavar="HOST:PORT",
        help=f"serve the run live to Foxglove over its WebSocket protocol (default {FOXGLOVE}; "
        "another host only when named)",
    )


def _add_run(sub: Sub) -> None:
    """``drive run``: the controller on a bus."""
    import can.cli

    from drive.settings.controller import DriveSettings, LogSettings

    run = sub.add_parser("run", help="the controller node on a CAN bus")
    run.add_argument("--config", help="YAML settings (see drive/settings/controller.py); defaults if absent")
    run.add_argument(
        "--duration",
        type=bounded(DriveSettings, "duration_s"),
        help="seconds; default: the file's, else until a signal",
    )
    run.add_argument("--log", help="traffic log file; the suffix picks the format (.blf, .mcap, .asc, ...)")
    run.add_argument(
        "--max-bytes",
        type=bounded(LogSettings, "max_bytes"),
        default=0,
        help="rotate the log at this size (0: never)",
    )
    add_foxglove_argument(run)
    add_set_argument(run, "the settings")
    run.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    can.cli.add_bus_arguments(run)
    run.set_defaults(func=_run)


def _add_commission(sub: Sub) -> None:
    """``drive commission``: an unknown axis measured, and settings written to run it."""
    import can.cli

    from drive.settings.controller import ControllerSettings

    com = sub.add_parser(
        "commission",
        help="measure an unknown axis (direction, inertia, friction) and write the settings to run it",
    )
    com.add_argument("--config", help="YAML settings: the drive's profile, node, bus, rate, encoder")
    com.add_argument(
        "--torque-limit",
        type=bounded(ControllerSettings, "torque_limit"),
        required=True,
        help="N m: no push asks more (required: the axis is unknown)",
    )
    com.add_argument(
        "--window",
        type=number(-1e9, 1e9),
        nargs=2,
        metavar=("LOW", "HIGH"),
        required=True,
        help="rad: the positions the axis may take (required; the axis starts inside)",
    )
    com.add_argument(
        "--out", default="commissioned.yaml", help="the settings written (default commissioned.yaml)"
    )
    com.add_argument(
        "--log", default="commission.blf", help="the traffic log it measured from (default commission.blf)"
    )
    add_set_argument(com, "the settings")
    com.add_argument("--json", action="store_true", help="print the result as one JSON object")
    can.cli.add_bus_arguments(com)
    com.set_defaults(func=_commission)


def _add_demo(sub: Sub) -> None:
    """``drive demo``: the controller against the emulator in its own process."""
    from drive.settings.controller import ControllerSettings, DriveSettings, ReferenceSettings
    from drive.settings.emulator import EmulatorSettings  # its plants, without importing the emulator

    demo = sub.add_parser("demo", help="the controller against the emulator in its own process")
    demo.add_argument(
        "--duration", type=bounded(DriveSettings, "duration_s"), default=20.0, help="seconds (default 20)"
    )
    demo.add_argument("--lockstep", action="store_true", help="advance the plant per command")
    demo.add_argument(
        "--k1", type=bounded(ControllerSettings, "k1"), default=7.0, help="observer gain (default 7)"
    )
    demo.add_argument(
        "--plant",
        choices=choices_of(EmulatorSettings, "plant"),
        default="lugre",
        help="emulated plant (default lugre)",
    )
    demo.add_argument(
        "--reference",
        choices=choices_of(ReferenceSettings, "type"),
        default="chirp",
        help="what to track (default chirp)",
    )
    demo.add_argument(
        "--log",
        default="traffic.blf",
        help="log file name in the run folder (.mcap: with decoded channels)",
    )
    add_foxglove_argument(demo)
    demo.add_argument("--out", help="run folder (default runs/demo-<time>)")
    demo.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    demo.set_defaults(func=_demo)


def _add_tune(sub: Sub) -> None:
    """``drive tune``: a logged run replayed with candidate gains."""
    from drive.settings.controller import ControllerSettings

    tune = sub.add_parser("tune", help="replay a logged run with candidate observer gains")
    tune.add_argument("log", help="any log python-can reads: .blf .mcap .asc .log .csv .trc .mf4")
    tune.add_argument("--dbc", help="DBC file (default: the settings', else dbc/drive.dbc)")
    tune.add_argument(
        "--config",
        help="the run's settings (default: its record beside the log, LOG.run.json, else controller.yaml)",
    )
    tune.add_argument("--axis", help="the axis to tune, as the summary names it (default: the first)")
    tune.add_argument(
        "--k1",
        type=bounded(ControllerSettings, "k1"),
        nargs="+",
        help="candidate gains (default 1 3 7 and the online one)",
    )
    tune.add_argument(
        "--vartheta",
        type=bounded(ControllerSettings, "vartheta"),
        nargs="+",
        help="candidate vartheta (default the online one)",
    )
    tune.add_argument(
        "--bandwidth",
        type=number(1e-3, 1e6),
        help="rad/s: also recommend tracking gains for it, within the delay the log shows",
    )
    tune.add_argument(
        "--alpha1",
        type=bounded(ControllerSettings, "alpha1"),
        nargs="+",
        help="tracking gains to predict in closed loop on the identified plant, with --alpha2 "
        "(a grid of both; the one not given is the run's)",
    )
    tune.add_argument("--alpha2", type=bounded(ControllerSettings, "alpha2"), nargs="+", help="see --alpha1")
    tune.add_argument("--out", help="folder for tune.json")
    tune.add_argument("--json", action="store_true", help="print the report as one JSON object")
    tune.set_defaults(func=_tune)


def _add_clear_fault(sub: Sub) -> None:
    """``drive clear-fault``."""
    import can.cli

    clear = sub.add_parser("clear-fault", help="ask the drive to clear a fault it latched")
    clear.add_argument("--config", help="the YAML settings of drive run")
    add_set_argument(clear, "the settings")
    can.cli.add_bus_arguments(clear)
    clear.set_defaults(func=_clear_fault)


def _add_monitor(sub: Sub) -> None:
    """``drive monitor``: a live view that only listens."""
    import can.cli

    monitor = sub.add_parser("monitor", help="a live view of a running loop; it only listens")
    monitor.add_argument("--config", help="the YAML settings of the run (profile, node, DBC, bus)")
    add_set_argument(monitor, "the settings")
    monitor.add_argument("--seconds", type=number(1e-3, 1e7), help="stop after this long (default: Ctrl-C)")
    monitor.add_argument(
        "--every", type=number(0.02, 60.0), default=0.25, help="refresh period, s (default 0.25)"
    )
    monitor.add_argument(
        "--log", help="play this traffic log (.blf, .mcap, ...) through the view instead of a bus"
    )
    monitor.add_argument(
        "--axis",
        help="the axis to watch, as the summary names it (on several buses: leg1.node2; default: the first)",
    )
    can.cli.add_bus_arguments(monitor)
    monitor.set_defaults(func=_monitor)


def _add_report(sub: Sub) -> None:
    """``drive report``: the plots of a run."""
    report = sub.add_parser("report", help="PNG plots of a run folder, from its traffic log")
    report.add_argument("run_dir")
    report.add_argument("--dbc", help="DBC file (default dbc/drive.dbc)")
    report.add_argument("--axis", help="the axis to plot, as the summary names it (default: the first)")
    report.set_defaults(func=_report)


def build_parser() -> argparse.ArgumentParser:
    parser, sub = program(
        "drive",
        "Adaptive friction compensation with no speed sensor, for a motor drive on CAN: the "
        "controller, a demo against the emulator, tuning from a traffic log.",
        "A first run: drive demo. Each command's options: drive COMMAND --help.",
    )
    for add in (_add_run, _add_commission, _add_demo, _add_tune, _add_clear_fault, _add_monitor, _add_report):
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        print(f"drive: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # as a shell reports a command a signal ended
        print(f"drive: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:  # Ctrl-C in a command that commands no drive (tune, report): no traceback
        print(f"drive {args.command}: stopped by SIGINT", file=sys.stderr)
        return 128 + signal.SIGINT
    except DriveError as exc:  # a fault or a dead bus outside a run (clear-fault, set-up)
        print(f"drive: error: {exc}", file=sys.stderr)
        return 1
    except (ConnectionError, OSError, ImportError) as exc:
        print(f"drive: error: {exc}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
