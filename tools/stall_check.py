"""Does ``hybrid-mpc`` stall? One run per case, a table of stalls and fuel.

    python tools/stall_check.py [--groups reference repeated varied held-out] [--json FILE]

Cases, each with ``--forecast persistence`` and ``cycle-detection`` (the economic master as
shipped):

* ``reference``: reference cycles 1-4, one repetition;
* ``repeated``: the same, ten bit-identical repetitions (``--repeat 10``);
* ``varied``: ten varied repetitions of each (:func:`nrmm.cycles.vary_repetitions`, its default
  variation, seed 100 + n as ``experiments/_cycle_detection_varied.py``);
* ``held-out``: generated cycles of every type, 90 s, seeds 601 and 602 (the held-out seeds of
  ``experiments/exp_economic.py``).

Per case: whether and when the machine stalled, the fuel, ΔSoC and the SoC-corrected fuel
``fuel − λ ΔSoC`` (λ = 1175 g per unit SoC), and the lowest shaft speed. The exit status is 1
when any case stalled.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import pandas as pd

from nrmm.control import make_strategy
from nrmm.cycles import CYCLE_TYPES, generate_cycle, reference_cycle, vary_repetitions
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

SOC_VALUE_G = 1175.0
FORECASTS = ("persistence", "cycle-detection")
GROUPS = ("reference", "repeated", "varied", "held-out")
HELD_OUT_SEEDS = (601, 602)
RAD_S_TO_RPM = 30.0 / math.pi


def cases(groups: list[str]) -> Iterator[tuple[str, pd.DataFrame, int]]:
    """``(label, cycle table, repetitions)`` of the chosen groups."""
    for n in (1, 2, 3, 4):
        if "reference" in groups:
            yield f"reference-{n}", reference_cycle(n), 1
        if "repeated" in groups:
            yield f"reference-{n} x10", reference_cycle(n), 10
        if "varied" in groups:
            yield f"reference-{n} varied x10", vary_repetitions(reference_cycle(n), 10, 100 + n), 1
    if "held-out" in groups:
        for kind in CYCLE_TYPES:
            for seed in HELD_OUT_SEEDS:
                yield f"{kind}:{seed}", generate_cycle(kind, 90.0, seed=seed), 1


def run(cycle: pd.DataFrame, repeats: int, forecast: str) -> dict[str, float | bool]:
    """Stall, fuel and speed figures of one ``hybrid-mpc`` run."""
    strategy = make_strategy("hybrid-mpc", forecaster=forecast)
    result = simulate(cycle, strategy, ParallelHybridPlant(), n_repeats=repeats)
    s, table = result.summary, result.table
    running = table.loc[~table["stalled"], "speed_rad_s"]
    delta_soc = float(s["total_delta_soc"])
    return {
        "stalled": bool(s["stalled"]),
        "stall_time_s": float(s["stall_time_s"]),
        "fuel_g": float(s["fuel_g"]) * repeats,
        "delta_soc": delta_soc,
        "fuel_corrected_g": float(s["fuel_g"]) * repeats - SOC_VALUE_G * delta_soc,
        "speed_min_rpm": float(running.min()) * RAD_S_TO_RPM,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--groups", nargs="+", choices=GROUPS, default=list(GROUPS))
    parser.add_argument("--forecasts", nargs="+", choices=FORECASTS, default=list(FORECASTS))
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    rows = []
    print("| case | forecast | stalled | stall s | fuel g | ΔSoC | corrected fuel g | min rpm |")
    print("|---|---|---|---|---|---|---|---|")
    for label, cycle, repeats in cases(args.groups):
        for forecast in args.forecasts:
            r = run(cycle, repeats, forecast)
            rows.append({"case": label, "forecast": forecast, **r})
            print(
                f"| {label} | {forecast} | {'yes' if r['stalled'] else 'no'} | "
                f"{r['stall_time_s']:.2f} | {r['fuel_g']:.2f} | {r['delta_soc']:+.4f} | "
                f"{r['fuel_corrected_g']:.2f} | {r['speed_min_rpm']:.0f} |",
                flush=True,
            )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    stalls = sum(r["stalled"] for r in rows)
    print(f"{stalls} of {len(rows)} runs stalled")
    return 1 if stalls else 0


if __name__ == "__main__":
    sys.exit(main())
