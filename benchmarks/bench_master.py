"""Benchmark: the master MPC step (section 4.3.5) in the closed loop of ``hybrid-mpc``.

One master step = the forecast over the N_p = 100 instants, up to 3 outer iterations of (inner
voltage relaxation, QP set-up and DAQP solve), every t_s,m = 0.25 s. The budget is the master
sampling time (250 ms); the dissertation's dSpace platform ran 3 FMPC iterations per master step.

Times are collected over full closed-loop runs of reference cycle 3 (189.84 s, 760 master steps)
per forecaster, in wall-clock time (``perf_counter``, what a real-time loop sees, including the
preemption of a shared machine) and in thread CPU time (``thread_time``). The real-time factor
is that of the whole cascaded controller + plant. Best of ``--repeats`` runs per case.

Prints a table and writes ``results/bench/master.json``. Run:
``python benchmarks/bench_master.py [--repeats 1] [--cycle 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

FIELDS = (
    "master_step_ms_p50",
    "master_step_ms_p99",
    "master_step_ms_max",
    "master_cpu_ms_p50",
    "master_cpu_ms_p99",
    "master_cpu_ms_max",
    "master_steps",
    "master_outer_iterations_mean",
    "master_outer_converged_share",
    "master_fallback_count",
    "slave_step_ms_p50",
    "controller_step_ms_p99",
    "realtime_factor",
)


def _case(cycle, forecaster: str, q_m: float, repeats: int) -> dict:
    best: dict | None = None
    for _ in range(repeats):
        strategy = make_strategy(
            "hybrid-mpc", forecaster=forecaster, cycle=cycle, q_m=q_m, cost="tracking"
        )
        s = simulate(cycle, strategy, ParallelHybridPlant()).summary
        row = {k: s[k] for k in FIELDS}
        if best is None or row["master_cpu_ms_p50"] < best["master_cpu_ms_p50"]:
            best = row
    assert best is not None
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--cycle", type=int, default=3)
    parser.add_argument("--out", default="results/bench/master.json")
    args = parser.parse_args()
    cycle = reference_cycle(args.cycle)
    cases = {}
    for forecaster in ("known", "persistence"):
        for q_m in (10.0, 0.1):
            name = f"{forecaster} Q_m={q_m:g}"
            print(f"running {name} ...", flush=True)
            cases[name] = _case(cycle, forecaster, q_m, args.repeats)
    header = (
        "| case | wall p50 ms | wall p99 ms | wall max ms | CPU p50 ms | CPU p99 ms | "
        "CPU max ms | outer it. | converged | fallbacks | real time x |"
    )
    print(header)
    print("|" + "---|" * 11)
    for name, r in cases.items():
        print(
            f"| {name} | {r['master_step_ms_p50']:.1f} | {r['master_step_ms_p99']:.1f} | "
            f"{r['master_step_ms_max']:.1f} | {r['master_cpu_ms_p50']:.1f} | "
            f"{r['master_cpu_ms_p99']:.1f} | {r['master_cpu_ms_max']:.1f} | "
            f"{r['master_outer_iterations_mean']:.2f} | {r['master_outer_converged_share']:.2f} | "
            f"{r['master_fallback_count']} | {r['realtime_factor']:.1f} |"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "cycle": args.cycle,
        "repeats": args.repeats,
        "budget_ms": 250.0,
        "machine": {"platform": platform.platform(), "load_average": os.getloadavg()},
        "cases": cases,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
