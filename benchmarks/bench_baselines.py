"""Benchmark: the ECMS step time and the DP solve time against the grid size.

* ECMS: a closed-loop ``ecms`` run of reference cycle 3 (18 984 steps): controller step
  (structured limits + candidate evaluation + slave MPC) p50/p99/max and the real-time factor;
  then the candidate evaluation alone (:func:`nrmm.control.ecms_split`) against the number of
  candidates, timed over the run's recorded states in thread CPU time.
* DP: :func:`nrmm.control.solve_dp` on the ECMS run's speed trajectory of reference cycle 3
  (189.84 s) for several SoC × ICE-level grids and DP steps.

Prints tables and writes ``results/bench/baselines.json``. Run:
``python benchmarks/bench_baselines.py [--repeats 1]``. Figures are the best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from nrmm.control import DpGrid, make_strategy, solve_dp
from nrmm.control.strategies.dp import dp_problem_from_run
from nrmm.control.strategies.ecms import ecms_split, pack_v0_r
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import SimulationResult, simulate

GRIDS = (
    (51, 51, 0.5),
    (101, 101, 0.5),
    (201, 101, 0.5),
    (101, 201, 0.5),
    (201, 201, 0.5),
    (101, 101, 0.25),
    (101, 101, 1.0),
)


def _ecms_run(plant, repeats: int) -> tuple[dict, SimulationResult]:
    best: dict | None = None
    result = None
    for _ in range(repeats):
        result = simulate(reference_cycle(3), make_strategy("ecms"), plant)
        s = result.summary
        row = {
            "simulated_s": s["duration_s"],
            "wall_s": s["wall_clock_s"],
            "realtime_factor": s["realtime_factor"],
            "controller_step_ms_p50": s["controller_step_ms_p50"],
            "controller_step_ms_p99": s["controller_step_ms_p99"],
            "controller_step_ms_max": s["controller_step_ms_max"],
            "slave_step_ms_p50": s["slave_step_ms_p50"],
            "fallback_count": s["fallback_count"],
        }
        if best is None or row["wall_s"] < best["wall_s"]:
            best = row
    if best is None or result is None:
        raise ValueError(f"repeats: expected >= 1, got {repeats!r}")
    return best, result


def _candidate_times(plant, table, n_candidates: int, n_samples: int = 4000) -> dict:
    """ecms_split alone over recorded states (thread CPU time per call)."""
    idx = np.linspace(0, len(table) - 1, n_samples).astype(int)
    rows = table.iloc[idx]
    times = []
    for w, load, soc, deg in zip(
        rows["speed_rad_s"], rows["load_power_W"], rows["soc"], rows["battery_degC"], strict=True
    ):
        g = plant.isg.max_torque_scalar(w, 630.0)
        lo, hi = plant.engine.torque_limits_scalar(w)
        t_dmd = load / w
        window = (min(max(lo, t_dmd - g), hi), max(min(hi, t_dmd + g), lo))
        start = time.thread_time()
        v0, r = pack_v0_r(plant.pack, soc, deg)
        ecms_split(plant.engine, plant.isg, v0, r, w, t_dmd, window, (-g, g), 2.6, n_candidates)
        times.append(time.thread_time() - start)
    t = np.asarray(times) * 1e3
    return {
        "n_candidates": n_candidates,
        "cpu_ms_p50": float(np.percentile(t, 50)),
        "cpu_ms_p99": float(np.percentile(t, 99)),
    }


def _dp_times(plant, problem, repeats: int) -> list[dict]:
    rows = []
    for n_soc, n_controls, dt in GRIDS:
        grid = DpGrid(dt_s=dt, n_soc=n_soc, n_controls=n_controls)
        best, sol = float("inf"), None
        for _ in range(repeats):
            sol = solve_dp(problem, plant, 0.5, grid=grid)
            best = min(best, sol.solve_time_s)
        if sol is None:
            raise ValueError(f"repeats: expected >= 1, got {repeats!r}")
        rows.append({
            "n_soc": n_soc, "n_controls": n_controls, "dt_s": dt, "n_steps": len(sol.torque_ice_Nm),
            "solve_s": best, "fuel_g": sol.fuel_g, "soc_value_g": sol.soc_value_g,
            "soc_end": float(sol.soc[-1]),
        })  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--out", default="results/bench/baselines.json")
    args = parser.parse_args()
    plant = ParallelHybridPlant()
    ecms, result = _ecms_run(plant, args.repeats)
    print("ECMS closed loop, reference-3 (189.84 s):")
    print(
        f"  wall {ecms['wall_s']:.2f} s, {ecms['realtime_factor']:.1f}x real time; controller "
        f"step p50 {ecms['controller_step_ms_p50']:.3f} ms, p99 "
        f"{ecms['controller_step_ms_p99']:.3f} ms, max {ecms['controller_step_ms_max']:.1f} ms "
        f"(slave alone p50 {ecms['slave_step_ms_p50']:.3f} ms), fallbacks "
        f"{ecms['fallback_count']}"
    )
    candidates = [_candidate_times(plant, result.table, n) for n in (11, 41, 161)]
    print(f"{'candidates':>10s} {'CPU p50 ms':>11s} {'CPU p99 ms':>11s}")
    for c in candidates:
        print(f"{c['n_candidates']:10d} {c['cpu_ms_p50']:11.3f} {c['cpu_ms_p99']:11.3f}")
    problem = dp_problem_from_run(result.table, plant)
    dp = _dp_times(plant, problem, args.repeats)
    print(f"{'n_soc':>6s} {'n_ctrl':>6s} {'dt s':>5s} {'steps':>6s} {'solve s':>8s} "
          f"{'fuel g':>8s} {'λ g/SoC':>8s}")  # fmt: skip
    for r in dp:
        print(
            f"{r['n_soc']:6d} {r['n_controls']:6d} {r['dt_s']:5.2f} {r['n_steps']:6d} "
            f"{r['solve_s']:8.2f} {r['fuel_g']:8.1f} {r['soc_value_g']:8.0f}"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "ecms_closed_loop_reference3": ecms,
        "ecms_candidates": candidates,
        "dp_reference3_on_ecms_speed": dp,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "repeats": args.repeats,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
