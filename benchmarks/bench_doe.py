"""Benchmark: optimal DoE speed. Target: optimise N = 6000 samples (60 s at 100 Hz)
for the Γ1/Γ2 structure in <= 60 s on this machine; scaling with N.

Reference models (Table 3.1 inputs: current of order 5, output order 5), identified from the
lab's 300 s a priori random excitation at 22.5 °C (cached lab run):

* ``linear``: one local model (the dissertation's linear reference, p = 12 parameters);
* ``gamma1``: the Γ1 structure itself (Z = [SoC, hyst], M = 30); the FIM holds the local models
  the design visits (``DOptimalDesign.active_models_``).

For each N: one value-and-gradient (adjoint, CPU seconds, best of 3) and a full projected
gradient ascent from a seeded random start under the load-cycle histogram bounds and the
limitation ratio at SoC 0.6 (CPU and wall seconds, steps, log det before/after).

Prints a table and writes ``results/bench/doe.json``. Run: ``python benchmarks/bench_doe.py``.
BLAS single-threaded: one core.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from nrmm.battery.doe.constraints import histogram_bounds, limit_bounds
from nrmm.battery.doe.fisher import log_det_and_gradient
from nrmm.battery.doe.optimizer import DOptimalDesign
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import SOC_COLUMN
from nrmm.battery.models.structures import GAMMA1, PartitionTerm

TARGET_S = 60.0
SOC = 0.6


def _models() -> dict[str, LmnCellModel]:
    from nrmm.lab import run_signal

    apriori = run_signal(
        "random",
        22.5,
        seed=1,
        duration_s=300.0,
        signal_kwargs=dict(soc_range=(0.45, 0.75), initial_soc=0.6),
    )
    linear = GAMMA1.with_changes(
        name="linear-reference", partitions=(PartitionTerm(SOC_COLUMN, 0.75),), n_local_models=1
    )
    return {
        "linear": LmnCellModel(linear).fit(apriori),
        "gamma1": LmnCellModel(GAMMA1).fit(apriori),
    }


def _bounds(model: LmnCellModel, n: int) -> tuple[np.ndarray, np.ndarray]:
    from nrmm.lab import load_cycle
    from nrmm.lab.excitation import limitation_ratio

    cycle = load_cycle(model.capacity_Ah_, model.dt_s_).current_A
    lower, upper = histogram_bounds(cycle, n, model.dt_s_, 6)
    return limit_bounds(lower, upper, SOC, -cycle.min(), cycle.max(), limitation_ratio)


def _case(model: LmnCellModel, n: int) -> dict[str, float]:
    lower, upper = _bounds(model, n)
    u0 = np.random.default_rng(0).uniform(lower, upper)
    grad_cpu = float("inf")
    for _ in range(3):
        c0 = time.process_time()
        log_det_and_gradient(model, u0, SOC)
        grad_cpu = min(grad_cpu, time.process_time() - c0)
    c0, w0 = time.process_time(), time.perf_counter()
    opt = DOptimalDesign(seed=0).fit(model, lower, upper, SOC)
    return {
        "n_samples": n,
        "gradient_cpu_s": grad_cpu,
        "optimise_cpu_s": time.process_time() - c0,
        "optimise_wall_s": time.perf_counter() - w0,
        "n_steps": int(opt.n_iter_),
        "log_det_start": float(opt.initial_log_det_),
        "log_det": float(opt.log_det_),
        "active_models": int(opt.active_models_.size),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1500, 3000, 6000, 12000])
    parser.add_argument("--out", default="results/bench/doe.json")
    args = parser.parse_args()
    models = _models()
    rows = []
    for name, model in models.items():
        for n in args.sizes:
            rows.append({"model": name, **_case(model, n)})
            r = rows[-1]
            print(
                f"{name:7s} N={n:6d}  gradient {1e3 * r['gradient_cpu_s']:8.1f} ms  "
                f"optimise {r['optimise_cpu_s']:7.2f} s CPU ({r['optimise_wall_s']:7.2f} s wall, "
                f"{r['n_steps']:3d} steps)  log det {r['log_det_start']:.1f} -> {r['log_det']:.1f}"
                f"  active models {r['active_models']}",
                flush=True,
            )
    target = [r for r in rows if r["n_samples"] == 6000]
    result = {
        "target": f"optimise N = 6000 in <= {TARGET_S:g} s",
        "met": all(r["optimise_cpu_s"] <= TARGET_S for r in target) if target else None,
        "rows": rows,
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
        "gradient": "reverse accumulation (adjoint of the fed-back recursion), O(N M p)",
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"target met: {result['met']}; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
