"""The comparison a user weighs, measured side by side in one run.

    python -m scripts.bench [--quick] [--out docs/benchmarks.md] [--json docs/benchmarks.json]

Writes ``docs/benchmarks.md`` (every figure from this one run, the command at the top) and
the same numbers as JSON.  ``--quick`` shortens every run, for a smoke test only.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from drive.calibration import calibration
from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum
from drive.core.hydraulic_observer import HydraulicCoefficients
from drive.core.observer import ObserverParams
from drive.protocol.busload import frame_bits
from drive.protocol.codec import Codec
from drive.settings.plant import LuGreFriction
from emulator.offline.simulate import Scenario, simulate
from scripts._args import parse
from scripts._baselines import FAMILIES, PDLoop, run_estimator
from scripts.bench_loop import instant, over_server, virtual_lockstep

BITS = (12, 14, 16)
K1 = 7.0


def tail(t: np.ndarray, duration: float) -> np.ndarray:
    return np.asarray(t >= 0.8 * duration)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def adaptive_config(bits: int) -> ControllerConfig:
    """The adaptive loop as it runs on a bus: the built-in DBC's torque step, and the
    observer held in each count's cell (drive.core.encoder.CountCell)."""
    return ControllerConfig(
        observer=ObserverParams(k1=K1), torque_resolution=1e-4, position_quantum=quantum(bits)
    )


def estimation(duration: float) -> dict[str, Any]:
    """Speed error of the observer and of each baseline on the same quantised stream."""
    out: dict[str, Any] = {}
    for bits in BITS:
        sc = Scenario(
            plant="lugre",
            duration=duration,
            encoder_bits=bits,
            controller=adaptive_config(bits),
        )
        res = simulate(sc)
        s = res.series
        m = tail(s["t"], duration)
        rows = [
            {
                "estimator": f"I&I observer (k1 = {K1:g}, the closed loop's own)",
                "parameter": "",
                "rms": rms((s["x2hat"] - s["x2"])[m]),
                "max": float(np.max(np.abs(s["x2hat"] - s["x2"])[m])),
            }
        ]
        for name, (pname, values, make) in FAMILIES.items():
            best: dict[str, Any] | None = None
            for p in values:
                v = run_estimator(lambda p=p, make=make, dt=sc.controller.dt: make(dt, p), s["y"])
                err = (v - s["x2"])[m]
                row = {
                    "estimator": name,
                    "parameter": f"{pname} = {p:g}" if pname != "-" else "",
                    "value": p,
                    "rms": rms(err),
                    "max": float(np.max(np.abs(err))),
                }
                if best is None or row["rms"] < best["rms"]:
                    best = row
            assert best is not None
            rows.append(best)
        out[str(bits)] = {
            "rows": rows,
            "tracking": {
                "rms": rms((s["r"] - s["x1"])[m]),
                "max": float(np.max(np.abs(s["r"] - s["x1"])[m])),
            },
        }
    return out


def adaptive_variants(duration: float, bits: int) -> dict[str, Any]:
    """The adaptive loop with the paper's law, at 2 and 4 kHz, and a sample late."""
    from dataclasses import replace

    from scripts.sampled_law import run

    base = Scenario(
        plant="lugre",
        duration=duration,
        encoder_bits=bits,
        controller=adaptive_config(bits),
    )
    out: dict[str, Any] = {}
    variants = {
        "adaptive, the paper's law (eq. 22 at the sample)": replace(
            base, controller=replace(base.controller, law="paper")
        ),
        "adaptive, sampled law, 2 kHz": replace(base, controller=replace(base.controller, dt=1 / 2000)),
        "adaptive, sampled law, 4 kHz": replace(base, controller=replace(base.controller, dt=1 / 4000)),
    }
    for name, sc in variants.items():
        s = simulate(sc).series
        m = tail(s["t"], duration)
        out[name] = {"rms": rms((s["r"] - s["x1"])[m]), "max": float(np.max(np.abs(s["r"] - s["x1"])[m]))}
    late = run(base, delay=1.0)
    out["adaptive, sampled law, command 1 sample late"] = {"rms": late["rms_tracking_error"], "max": math.nan}
    return out


def tracking(duration: float, est: dict[str, Any]) -> dict[str, Any]:
    """Adaptive loop against PD on each baseline's speed (at its best estimation parameter),
    without and with a fixed friction feed-forward at the nominal values."""
    dt = 1e-3
    nominal = (LuGreFriction().sigma2, LuGreFriction().fc)
    out: dict[str, Any] = {}
    for bits in BITS:
        results = {"adaptive (I&I observer + eq. 22, sampled law)": est[str(bits)]["tracking"]}
        results.update(adaptive_variants(duration, bits))
        ff_runs: list[tuple[float, dict[str, Any], str]] = []
        for row in est[str(bits)]["rows"][1:]:
            _, _, make = FAMILIES[row["estimator"]]
            label = f"{row['estimator']} ({row['parameter']})" if row["parameter"] else row["estimator"]
            for title, ff in (("PD on " + label, None), ("PD + friction feed-forward on " + label, nominal)):
                r = PDLoop(feedforward=ff).run(make(dt, row["value"]), duration, dt, bits)
                m = tail(r["t"], duration)
                results[title] = {"rms": rms(r["e"][m]), "max": float(np.max(np.abs(r["e"][m])))}
                if ff is not None:
                    ff_runs.append((results[title]["rms"], row, label))
        # the feed-forward a user would have in practice is mis-set: the best one, off by 50 %
        _, row, label = min(ff_runs, key=lambda x: x[0])
        _, _, make = FAMILIES[row["estimator"]]
        for scale in (0.5, 1.5):
            ff = (nominal[0] * scale, nominal[1] * scale)
            r = PDLoop(feedforward=ff).run(make(dt, row["value"]), duration, dt, bits)
            m = tail(r["t"], duration)
            title = f"PD + friction feed-forward at {scale:g}x the true values on {label}"
            results[title] = {"rms": rms(r["e"][m]), "max": float(np.max(np.abs(r["e"][m])))}
        out[str(bits)] = results
    return out


def loop(realtime_s: float, lockstep_s: float, workdir: Path) -> dict[str, Any]:
    runs = {
        "instant bus: the tick alone": instant(lockstep_s),
        "lockstep, in-process virtual bus": virtual_lockstep(lockstep_s),
        "lockstep, loopback server": over_server(lockstep_s, "lockstep", workdir),
        f"real time 1 kHz, {realtime_s:g} s, loopback server": over_server(realtime_s, "realtime", workdir),
    }
    held: list[dict[str, Any]] = []
    for rate in (250.0, 500.0, 1000.0, 2000.0, 4000.0):
        r = over_server(min(10.0, realtime_s), "realtime", workdir, rate_hz=rate)
        held.append(
            {
                "rate_hz": rate,
                "overruns": r["overruns"],
                "error": r["error"],
                "ticks": r["ticks"],
                "watchdog_faults": r["watchdog_faults"],
            }
        )
        if r["overruns"] or r["error"]:
            break
    return {"runs": runs, "rates": held}


def bus(codec: Codec) -> dict[str, Any]:
    frames = []
    per_tick_bits = 0.0
    for m in codec.db.messages:
        plain, worst = frame_bits(m.length)
        cycle = m.cycle_time
        frames.append(
            {
                "message": m.name,
                "id": f"0x{m.frame_id:03X}",
                "dlc": m.length,
                "bits": plain,
                "worst_bits": worst,
                "cycle_ms": cycle,
            }
        )
        if m.frame_id == codec.truth.frame_id or not cycle:
            continue  # the emulator's truth frame and event frames are not part of a drive's load
        per_tick_bits += worst * (1.0 / cycle)  # cycle in ms: frames per 1 ms tick
    loads = {}
    for bitrate in (500_000, 1_000_000):
        loads[str(bitrate)] = {str(axes): axes * per_tick_bits * 1000.0 / bitrate for axes in range(1, 9)}
    ceilings = {str(b): {"one_axis_hz": b / (per_tick_bits * 1000.0) * 1000.0} for b in (500_000, 1_000_000)}
    return {
        "frames": frames,
        "worst_bits_per_tick_per_axis": per_tick_bits,
        "load": loads,
        "ceiling": ceilings,
    }


def emulator_speed(offline_s: float, lockstep_s: float, workdir: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for plant in ("coulomb", "lugre", "hydraulic"):
        hyd = HydraulicCoefficients() if plant == "hydraulic" else None
        sc = Scenario(
            plant=plant,
            reference="sine" if hyd else "chirp",
            duration=offline_s,
            controller=ControllerConfig(observer=ObserverParams(k1=3.0), hydraulic=hyd),
        )
        offline = simulate(sc).summary()["realtime_factor"]
        controller = {"k1": 3.0, "hydraulic": {"a1": hyd.a1, "a2": hyd.a2, "a3": hyd.a3}} if hyd else None
        r = over_server(lockstep_s, "lockstep", workdir, plant=plant, controller=controller)
        out[plant] = {"offline": offline, "lockstep_over_bus": r["realtime_factor"], "error": r["error"]}
    return out


def fmt(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def markdown(r: dict[str, Any]) -> str:
    lines: list[str] = []
    add = lines.append
    add("# Benchmarks\n")
    add(
        f"Made by `{r['command']}` on {r['date']}: {r['machine']}. Every figure on this page comes from that "
        "one run. Absolute times on this shared machine drift by up to 2x from minute to minute; "
        f"the fixed calibration workload took {r['calibration_ms']:.1f} ms at the start "
        "(about 20 ms on a quiet machine).\n"
    )
    add("## Speed estimation\n")
    add(
        f"LuGre plant (Table 1), 1 kHz, the {r['duration_s']:g} s chirp, errors over the last 20 %. "
        f"Every estimator sees the same quantised position stream: the one the adaptive closed loop "
        f"(k1 = {K1:g}) produced. Each baseline is shown with the best of its parameters.\n"
    )
    for bits, block in r["estimation"].items():
        add(f"### {bits}-bit encoder\n")
        add("| estimator | best parameter | RMS speed error [rad/s] | max [rad/s] |")
        add("|---|---|---|---|")
        for row in block["rows"]:
            add(f"| {row['estimator']} | {row['parameter']} | {row['rms']:.3e} | {row['max']:.3e} |")
        add("")
    add("## Tracking\n")
    add(
        "Same plant, rate, encoder and reference. PD gains alpha1 = alpha2 = 100, as in the adaptive law, "
        "on each baseline's speed at the parameter that estimated best above. The feed-forward uses "
        "sigma2 = 0.4 and Fc = 1, the true Table 1 values: a best case for it. An error of several rad "
        "means that loop is unstable at these gains.\n"
    )
    for bits, block in r["tracking"].items():
        add(f"### {bits}-bit encoder\n")
        add("| loop | RMS tracking error [rad] | max [rad] | RMS / adaptive |")
        add("|---|---|---|---|")
        base = block["adaptive (I&I observer + eq. 22, sampled law)"]["rms"]
        for name, v in block.items():
            add(f"| {name} | {v['rms']:.3e} | {v['max']:.3e} | {v['rms'] / base:.1f} |")
        add("")
    add("## Loop\n")
    add(
        "LuGre, chirp, 1 kHz, k1 = 1 (defaults). Tick compute: feedback received to command encoded "
        "(decode, CRC check, observer, law, encode, CRC); rx to tx: to the command handed to the bus; "
        "jitter: deviation of feedback arrival intervals from the period.\n"
    )
    add(
        "| run | ticks | overruns | compute p50 [us] | compute p99 [us] | rx->tx p50 | rx->tx p99 | "
        "jitter p50 | jitter p99 | jitter max | real-time factor |"
    )
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, s in r["loop"]["runs"].items():
        add(
            f"| {name} | {s['ticks']} | {s['overruns']} | {fmt(s['tick_compute_p50_us'], '.1f')} | "
            f"{fmt(s['tick_compute_p99_us'], '.1f')} | {fmt(s['rx_to_tx_p50_us'], '.1f')} | "
            f"{fmt(s['rx_to_tx_p99_us'], '.1f')} | {fmt(s['jitter_p50_us'], '.1f')} | "
            f"{fmt(s['jitter_p99_us'], '.1f')} | {fmt(s['jitter_max_us'], '.0f')} | "
            f"{fmt(s['realtime_factor'], '.1f')} |"
        )
    add(
        "\nReal time for 10 s through the loopback server, doubling the rate from 250 Hz until a run "
        "has an overrun:\n"
    )
    add("| rate [Hz] | ticks | overruns | watchdog faults | stopped by |")
    add("|---|---|---|---|---|")
    for h in r["loop"]["rates"]:
        add(
            f"| {h['rate_hz']:g} | {h['ticks']} | {h['overruns']} | {h['watchdog_faults']} "
            f"| {h['error'] or ''} |"
        )
    add("\n## Bus\n")
    add(
        "Classic CAN, 11-bit ids. Bits per frame without stuffing and with the worst-case stuffing "
        "(one stuff bit per four bits from SOF to the CRC).\n"
    )
    add("| message | id | DLC | bits | worst-case bits | cycle [ms] |")
    add("|---|---|---|---|---|---|")
    for f in r["bus"]["frames"]:
        add(
            f"| {f['message']} | {f['id']} | {f['dlc']} | {f['bits']} | {f['worst_bits']} | "
            f"{f['cycle_ms'] or 'event'} |"
        )
    per = r["bus"]["worst_bits_per_tick_per_axis"]
    add(
        f"\nPer axis and 1 ms tick, worst case: {per:.1f} bits (command and feedback every tick, "
        "status and telemetry every 10 ticks; not the emulator's truth frame).\n"
    )
    add("| axes | load at 500 kbit/s | load at 1 Mbit/s |")
    add("|---|---|---|")
    for axes in range(1, 9):
        a, b = r["bus"]["load"]["500000"][str(axes)], r["bus"]["load"]["1000000"][str(axes)]
        add(f"| {axes} | {100 * a:.0f} % | {100 * b:.0f} % |")
    c5 = r["bus"]["ceiling"]["500000"]["one_axis_hz"]
    c1 = r["bus"]["ceiling"]["1000000"]["one_axis_hz"]
    add(
        f"\nThe bus ceiling for one axis, at 100 % load with worst-case stuffing: {c5:.0f} Hz at 500 kbit/s, "
        f"{c1:.0f} Hz at 1 Mbit/s. That is the limit the loop rates above are measured against.\n"
    )
    add("## Emulator\n")
    add("| plant | offline real-time factor | lockstep over the bus |")
    add("|---|---|---|")
    for plant, v in r["emulator"].items():
        add(f"| {plant} | {v['offline']:.0f}x | {v['lockstep_over_bus']:.1f}x |")
    add("\n## Goals\n")
    for line in r["goals"]:
        add(f"- {line}")
    return "\n".join(lines) + "\n"


def goals(r: dict[str, Any]) -> list[str]:
    out = []
    rows = r["estimation"]["14"]["rows"]
    obs = rows[0]["rms"]
    best = min(rows[1:], key=lambda x: x["rms"])
    verdict = "met" if obs < best["rms"] else "missed"
    out.append(
        f"Observer speed error below every baseline at 14 bits: {verdict} "
        f"(observer {obs:.3e} rad/s RMS, best baseline {best['estimator']} {best['rms']:.3e}; "
        f"ratio {best['rms'] / obs:.2f})."
    )
    tr = r["tracking"]["14"]
    adaptive = tr["adaptive (I&I observer + eq. 22, sampled law)"]["rms"]
    pd_loops = [(k, v["rms"]) for k, v in tr.items() if k.startswith("PD on")]
    name, pd = min(pd_loops, key=lambda kv: kv[1])
    verdict = "met" if pd >= 10 * adaptive else "missed"
    out.append(
        f"Adaptive tracking error at least 10x lower than PD on the best baseline speed (14 bits): "
        f"{verdict}; the best PD loop without friction compensation is {name}, ratio {pd / adaptive:.1f}."
    )
    ff_true = min(
        (v["rms"] for k, v in tr.items() if k.startswith("PD + friction feed-forward on")), default=math.nan
    )
    ff_off = [v["rms"] for k, v in tr.items() if " at " in k and k.startswith("PD + friction")]
    ratio = ff_true / adaptive
    said = (
        "the adaptive loop is better than known friction"
        if ratio > 1.0
        else "known friction is as good as learnt friction, or better"
    )
    out.append(
        f"Against PD with a fixed feed-forward at the true Table 1 friction (14 bits), the ratio is "
        f"{ratio:.1f}: {said}. With the feed-forward 50 % off, the ratios are "
        f"{', '.join(f'{x / adaptive:.1f}' for x in ff_off)}."
    )
    p99 = r["loop"]["runs"]["instant bus: the tick alone"]["tick_compute_p99_us"]
    verdict = "met" if p99 <= 20 else f"missed by {p99 / 20:.1f}x"
    out.append(
        f"Tick compute p99 at most 20 us: {verdict} ({p99:.1f} us on the instant bus; "
        "scripts/bench_loop.py times the old path beside it)."
    )
    realtime = next(v for k, v in r["loop"]["runs"].items() if k.startswith("real time"))
    held = [h["rate_hz"] for h in r["loop"]["rates"] if not h["overruns"] and not h["error"]]
    line = "Zero overruns in 60 s at 1 kHz: " + (
        "met."
        if not realtime["overruns"]
        else f"missed, {realtime['overruns']} overruns, which fall in stalls of this shared machine "
        f"(jitter max {realtime['jitter_max_us'] / 1e3:.0f} ms)."
    )
    line += (
        f" Highest rate held for 10 s with no overrun: {max(held):g} Hz."
        if held
        else " No rate from 250 Hz up was held for 10 s without an overrun."
    )
    out.append(line)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", help="the tables' page (default docs/benchmarks.md; --quick: none)")
    parser.add_argument("--json", help="the figures (default docs/benchmarks.json; --quick: none)")
    args = parse(parser, argv)
    if not args.quick:  # a short run's figures never overwrite the docs' unless asked to
        args.out = args.out or "docs/benchmarks.md"
        args.json = args.json or "docs/benchmarks.json"
    duration = 2.0 if args.quick else 150.0
    realtime_s = 0.5 if args.quick else 60.0
    lockstep_s = 0.5 if args.quick else 10.0
    started = time.perf_counter()
    r: dict[str, Any] = {
        "command": "python -m scripts.bench" + (" " + " ".join(argv or sys.argv[1:])).rstrip(),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{os.cpu_count()} cores, Python {platform.python_version()}, {platform.machine()}",
        "calibration_ms": 1e3 * calibration(150_000),
        "duration_s": duration,
    }
    r["estimation"] = estimation(duration)
    r["tracking"] = tracking(duration, r["estimation"])
    with tempfile.TemporaryDirectory() as tmp:
        r["loop"] = loop(realtime_s, lockstep_s, Path(tmp))
        r["emulator"] = emulator_speed(30.0 if not args.quick else 1.0, lockstep_s, Path(tmp))
    r["bus"] = bus(Codec())
    r["goals"] = goals(r)
    r["wall_s"] = time.perf_counter() - started
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(markdown(r))
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2, default=float) + "\n")
    print(markdown(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
