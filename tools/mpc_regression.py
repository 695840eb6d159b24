"""Fuel and final SoC of ``hybrid-mpc`` on reference cycles, written or compared to a file.

A check that a change of the controller's implementation (not of its design) leaves its results
alone: run it before the change with ``--write``, after it with ``--compare``. ::

    python tools/mpc_regression.py --write results/bench/mpc_before.json
    python tools/mpc_regression.py --compare results/bench/mpc_before.json

The strategy is the shipped one (cycle-detection forecast; the economic master cost, or
``--cost tracking``), one repetition of each cycle. ``--compare`` prints both figures and their
differences and exits with status 1 when the fuel differs by more than ``--fuel-tolerance-g``
or the final SoC by more than ``--soc-tolerance`` (defaults 1e-6 g and 1e-9: solver tolerance,
far below any effect of a change of design).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate


def figures(cycles: list[int], cost: str = "economic") -> dict[str, dict[str, float]]:
    """``{"reference-n": {"fuel_g", "soc_final"}}`` of ``hybrid-mpc`` with the master ``cost``."""
    out = {}
    for n in cycles:
        plant = ParallelHybridPlant()
        soc0 = plant.pack.initial_state().soc
        s = simulate(reference_cycle(n), make_strategy("hybrid-mpc", cost=cost), plant).summary
        out[f"reference-{n}"] = {
            "fuel_g": float(s["fuel_g"]),
            "soc_final": float(soc0 + s["total_delta_soc"]),
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="FILE")
    group.add_argument("--compare", metavar="FILE")
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--cost", choices=("economic", "tracking"), default="economic")
    parser.add_argument("--fuel-tolerance-g", type=float, default=1e-6)
    parser.add_argument("--soc-tolerance", type=float, default=1e-9)
    args = parser.parse_args()
    now = figures(args.cycles, args.cost)
    if args.write:
        path = Path(args.write)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(now, indent=2) + "\n")
        print(json.dumps(now, indent=2))
        print(f"wrote {path}")
        return 0
    before = json.loads(Path(args.compare).read_text())
    ok = True
    print("| cycle | fuel before g | fuel after g | Δ fuel g | SoC before | SoC after | Δ SoC |")
    print("|---|---|---|---|---|---|---|")
    for name, after in now.items():
        if name not in before:
            print(f"{name}: not in {args.compare}", file=sys.stderr)
            ok = False
            continue
        b = before[name]
        d_fuel = after["fuel_g"] - b["fuel_g"]
        d_soc = after["soc_final"] - b["soc_final"]
        ok &= abs(d_fuel) <= args.fuel_tolerance_g and abs(d_soc) <= args.soc_tolerance
        print(
            f"| {name} | {b['fuel_g']:.9f} | {after['fuel_g']:.9f} | {d_fuel:.2e} | "
            f"{b['soc_final']:.12f} | {after['soc_final']:.12f} | {d_soc:.2e} |"
        )
    print("unchanged within tolerance" if ok else "CHANGED beyond tolerance")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
