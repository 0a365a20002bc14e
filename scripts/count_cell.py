"""The observer fed count centres or held in each count's cell, by measurement.

    python -m scripts.count_cell [--duration 150] [--k1 1 3 7] [--json FILE]

Offline (``emulator.offline.simulate``), the paper's chirp, 150 s, the sampled law: for each
plant (Coulomb, whose model the observer has exactly; LuGre, whose it has not), gain k1,
encoder of 14 and 16 bits and loop rate of 1, 2 and 4 kHz, the RMS tracking error over
the last 20 % of the run with the observer fed each count's centre as an exact position
(``--no-count-cell``, the old way) and held within the inner half of each count's cell
(``drive.core.encoder.CountCell``, the default), each from four initial positions
(0.1, 0.3, -0.2, 0.5 rad): one run's figure moves by tens of percent with its start on
LuGre, their geometric mean much less.  Prints the table of ``docs/sampled-law.md``;
about six minutes on two cores.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from multiprocessing import Pool
from typing import Any

from drive.core.controller import ControllerConfig
from drive.core.encoder import quantum
from drive.core.observer import ObserverParams
from emulator.offline.simulate import Scenario, simulate
from scripts._args import parse

STARTS = (0.1, 0.3, -0.2, 0.5)
RATES = (1000.0, 2000.0, 4000.0)
BITS = (14, 16)


def one(job: tuple[str, float, int, float, bool, float, float]) -> float:
    plant, k1, bits, rate, cell, x1_0, duration = job
    config = ControllerConfig(
        dt=1.0 / rate,
        observer=ObserverParams(k1=k1),
        position_quantum=quantum(bits) if cell else None,
    )
    scenario = Scenario(plant=plant, duration=duration, controller=config, encoder_bits=bits, x1_0=x1_0)
    return float(simulate(scenario).summary()["rms_tracking_error"])


def table(duration: float, gains: list[float]) -> list[dict[str, Any]]:
    keys = [
        (plant, k1, bits, rate, cell)
        for plant in ("coulomb", "lugre")
        for k1 in gains
        for bits in BITS
        for cell in (False, True)
        for rate in RATES
    ]
    jobs = [(*key, x, duration) for key in keys for x in STARTS]
    with Pool(os.cpu_count()) as pool:
        errors = pool.map(one, jobs)
    rows = []
    for i, (plant, k1, bits, rate, cell) in enumerate(keys):
        runs = errors[i * len(STARTS) : (i + 1) * len(STARTS)]
        mean = math.exp(sum(math.log(e) for e in runs) / len(runs))
        rows.append(
            {
                "plant": plant,
                "k1": k1,
                "bits": bits,
                "rate_hz": rate,
                "count_cell": cell,
                "rms_e": mean,
                "runs": runs,
            }
        )
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    by = {(r["plant"], r["k1"], r["bits"], r["count_cell"], r["rate_hz"]): r["rms_e"] for r in rows}
    lines = [
        "| plant, k1, bits | observer fed | 1 kHz | 2 kHz | 4 kHz | 2 kHz / 1 kHz | 4 kHz / 1 kHz |",
        "|---|---|---|---|---|---|---|",
    ]
    for plant, k1, bits in dict.fromkeys((r["plant"], r["k1"], r["bits"]) for r in rows):
        for cell in (False, True):
            e = [by[(plant, k1, bits, cell, rate)] for rate in RATES]
            name = "the cell's inner half" if cell else "count centres"
            lines.append(
                f"| {plant}, {k1:g}, {bits} | {name} | {e[0]:.3e} | {e[1]:.3e} | {e[2]:.3e} | "
                f"{e[1] / e[0]:.2f} | {e[2] / e[0]:.2f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--k1", type=float, nargs="+", default=[1.0, 3.0, 7.0])
    parser.add_argument("--json", help="also write the rows to this file")
    args = parse(parser, argv, duration=2.0, k1=[3.0])
    rows = table(args.duration, args.k1)
    print(markdown(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {"command": " ".join(["scripts/count_cell.py", *sys.argv[1:]]), "rows": rows}, f, indent=2
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
