"""Choosing the cycle detection's phase window on training tables, in the closed loop.

    python tools/phase_window_trial.py [--windows 0 4 8 16] [--variations varied identical]

``hybrid-mpc`` as shipped (economic master, cycle detection) with
``CycleDetectionParameters.phase_window_s`` at each window (0: the forecast one period back, the
dissertation), and ECMS for scale, over ten repetitions of generated 90 s cycles of each type
(seeds 21 and 22, the training seeds of ``experiments/exp_economic_repeated.py``), varied
(``nrmm.cycles.vary_repetitions``, seed 500 + the cycle's seed) and identical. SoC-corrected
fuel ``m − λ ΔSoC`` with the machine file's λ (``master_charge_value_g``). No reference cycle and
no held-out seed is used: they check the choice (``experiments/exp_master.py``,
``exp_economic_repeated.py``). Prints one table per variation and the summed fuel per window.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from nrmm.control import make_strategy
from nrmm.control.forecast.cycle_detection import CycleDetectionParameters, CycleDetector
from nrmm.cycles import CYCLE_TYPES, generate_cycle, vary_repetitions
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.simulation import repeat_cycle, simulate

SEEDS, REPETITIONS, CYCLE_S = (21, 22), 10, 90.0


def training_table(kind: str, seed: int, variation: str):
    cycle = generate_cycle(kind, CYCLE_S, seed=seed)
    if variation == "varied":
        return vary_repetitions(cycle, REPETITIONS, 500 + seed)
    return repeat_cycle(cycle, REPETITIONS).drop(columns=["repetition"])


def corrected_fuel(job: tuple[str, int, str, float | None]) -> float:
    """SoC-corrected fuel (g) of one closed loop; window ``None``: ECMS."""
    kind, seed, variation, window = job
    if window is None:
        strategy = make_strategy("ecms")
    else:
        detector = CycleDetector(CycleDetectionParameters(phase_window_s=window))
        strategy = make_strategy("hybrid-mpc", cost="economic", forecaster=detector)
    s = simulate(training_table(kind, seed, variation), strategy, ParallelHybridPlant()).summary
    value = PowertrainConfig().controller.master_charge_value_g
    return float(s["fuel_g"]) - value * float(s["total_delta_soc"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=float, nargs="+", default=[0.0, 4.0, 8.0, 16.0])
    parser.add_argument("--variations", nargs="+", default=["varied", "identical"])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    columns: list[float | None] = [*args.windows, None]
    tables = [(k, s, v) for v in args.variations for k in CYCLE_TYPES for s in SEEDS]
    jobs = [(k, s, v, w) for k, s, v in tables for w in columns]
    with ProcessPoolExecutor(args.workers) as pool:
        fuel = dict(zip(jobs, pool.map(corrected_fuel, jobs), strict=True))
    names = [f"window {w:g} s" if w is not None else "ECMS" for w in columns]
    for variation in args.variations:
        print(f"\n{variation} repetitions, SoC-corrected fuel g")
        print("| table | " + " | ".join(names) + " |")
        print("|---|" + "---|" * len(names))
        rows = [t for t in tables if t[2] == variation]
        for k, s, v in rows:
            print(f"| {k}:{s} | " + " | ".join(f"{fuel[(k, s, v, w)]:.1f}" for w in columns) + " |")
        sums = [sum(fuel[(k, s, v, w)] for k, s, v in rows) for w in columns]
        print("| sum | " + " | ".join(f"{x:.1f}" for x in sums) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
