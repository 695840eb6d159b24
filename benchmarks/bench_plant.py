"""Benchmark: plant + conventional controller against real time (target >= 200x), and the LMN
pack's step against the plant's 10 ms step (target <= 500 µs, 5 % of it).

Prints a table and writes ``results/bench/plant.json``. Run: ``python benchmarks/bench_plant.py``.
Each figure is the best of ``--repeats`` runs (wall clock, one core).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.powertrain.lmn_pack import LmnPack
from nrmm.simulation import simulate

TARGET = 200.0
PACK_STEP_TARGET_US = 500.0  # the LMN pack's step: at most 5 % of the plant's 10 ms step


class _Sharing:
    """A fixed-rule hybrid strategy, only to time the hybrid plant path."""

    name = "bench-sharing"

    def reset(self, plant, first):
        return 136.0

    def step(self, obs):
        w = obs.speed_rad_s
        demand = obs.load_power_W / w + 60.0 * (136.0 - w)
        t_ice = min(60e3 / w, demand)
        return t_ice, demand - t_ice


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="results/bench/plant.json")
    args = parser.parse_args()

    conventional = ConventionalPlant()
    hybrid = ParallelHybridPlant(engine=conventional.engine)
    rows = []
    for number in (1, 2, 3, 4):
        cycle = reference_cycle(number)
        sim_s = len(cycle) * 0.01
        wall = _best(
            lambda c=cycle: simulate(c, make_strategy("conventional"), conventional), args.repeats
        )
        rows.append(
            {"case": f"conventional, reference-{number}", "simulated_s": sim_s, "wall_s": wall}
        )
    cycle = reference_cycle(3)
    wall = _best(lambda: simulate(cycle, _Sharing(), hybrid), args.repeats)
    rows.append({"case": "hybrid plant + rule, reference-3", "simulated_s": 189.84, "wall_s": wall})
    lmn_pack = LmnPack(hybrid.config.battery, dt_s=hybrid.dt_s)
    lmn_hybrid = ParallelHybridPlant(engine=conventional.engine, isg=hybrid.isg, pack=lmn_pack)
    wall = _best(lambda: simulate(cycle, _Sharing(), lmn_hybrid), args.repeats)
    rows.append(
        {"case": "hybrid plant (LMN pack) + rule, ref-3", "simulated_s": 189.84, "wall_s": wall}
    )
    n_pack = 5000
    power = (40e3 * np.sin(np.arange(n_pack) * 0.02)).tolist()

    def lmn_pack_only():  # what the plant asks of its pack in one step
        state = lmn_pack.initial_state()
        for k in range(n_pack):
            current, _ = lmn_pack.current_for_power_A(state, power[k])
            lmn_pack.voltage_V(state, current)
            state = lmn_pack.step(state, current, 0.01)

    rows.append({"case": "LMN pack step only", "simulated_s": n_pack * 0.01,
                 "wall_s": _best(lmn_pack_only, args.repeats)})  # fmt: skip

    # the plant step alone (no strategy, no post-processing)
    n = 20000
    load = (60e3 + 30e3 * np.sin(np.arange(n) * 0.01)).tolist()

    def plant_only():
        state = conventional.initial_state(140.0)
        for k in range(n):
            w = state.speed_rad_s
            state, *_ = conventional.step(state, load[k] / w + 60.0 * (140.0 - w), 0.0, load[k])
        if state.stalled:
            raise RuntimeError("benchmark plant stalled: the timing would be meaningless")

    rows.append({"case": "conventional plant step only", "simulated_s": n * 0.01,
                 "wall_s": _best(plant_only, args.repeats)})  # fmt: skip
    for row in rows:
        row["realtime_factor"] = row["simulated_s"] / row["wall_s"]
        row["us_per_step"] = row["wall_s"] / (row["simulated_s"] / 0.01) * 1e6

    print(f"{'case':40s} {'sim s':>8s} {'wall s':>8s} {'x real time':>12s} {'µs/step':>8s}")
    for row in rows:
        print(
            f"{row['case']:40s} {row['simulated_s']:8.2f} {row['wall_s']:8.3f} "
            f"{row['realtime_factor']:12.0f} {row['us_per_step']:8.1f}"
        )
    closed_loop = [r for r in rows if r["case"].startswith("conventional, ")]
    worst = min(r["realtime_factor"] for r in closed_loop)
    print(f"worst conventional closed loop: {worst:.0f}x real time (target >= {TARGET:.0f}x): "
          f"{'met' if worst >= TARGET else 'NOT met'}")  # fmt: skip
    pack_us = next(r["us_per_step"] for r in rows if r["case"] == "LMN pack step only")
    pack_met = pack_us <= PACK_STEP_TARGET_US
    print(f"LMN pack step: {pack_us:.0f} µs of the plant's 10 ms step (target <= "
          f"{PACK_STEP_TARGET_US:.0f} µs): {'met' if pack_met else 'NOT met'}")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "rows": rows,
        "worst_conventional_realtime_factor": worst,
        "target_realtime_factor": TARGET,
        "met": worst >= TARGET,
        "lmn_pack_step_us": pack_us,
        "lmn_pack_step_target_us": PACK_STEP_TARGET_US,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "repeats": args.repeats,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
