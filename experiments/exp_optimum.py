"""Experiment: the offline optimum with the speed as a decision, against the real-time strategies.

For each reference cycle (one pass, SoC 0.5 at the start):

1. **The bound**: :func:`nrmm.control.strategies.dp_speed.solve_speed_dp` (speed and ICE torque
   per 0.5 s step, the plant relaxed: no shaft inertia, no lags or rate limits; module notes) at
   the default grid (21 speeds, 101 torques, 101 SoC nodes, 0.5 s) and at a finer one (41
   speeds, 201 torques, 0.25 s): its model fuel, the marginal value of charge λ, the mean speed.
2. **Its replay**: the plan through the slave in the 10 ms closed loop
   (:class:`~nrmm.control.strategies.dp.DpReplayStrategy` on
   :meth:`~nrmm.control.strategies.dp_speed.SpeedDpSolution.replay_plan`): a feasible run.
3. **The strategies**: conventional, ``hybrid-rule``, ECMS and ``hybrid-mpc`` (economic master,
   cycle detection: the shipped defaults).

All fuel SoC-corrected with the bound's λ of that cycle (fine grid): ``m − λ ΔSoC``. Reported:
each run's corrected fuel and its distance to the bound, to the replay and to the physical
floor (the cycle's net load energy at the engine map's best BSFC). The targets (the
issue's): ``hybrid-mpc`` within 1 % of the replay on every cycle and never below the bound.

Run: ``python experiments/exp_optimum.py [--force]`` (about 3 min; cached per cycle by
configuration and code version).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.strategies.dp import DpGrid, DpReplayStrategy
from nrmm.control.strategies.dp_speed import solve_speed_dp
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.simulation import ConventionalStrategy, simulate

OUT = Path("results/experiments/optimum")
CYCLES = (1, 2, 3, 4)
STRATEGIES = ("conventional", "hybrid-rule", "ecms", "hybrid-mpc")
GRIDS = {"default": (DpGrid(), 21), "fine": (DpGrid(dt_s=0.25, n_controls=201), 41)}
RPM = 60.0 / (2.0 * np.pi)


def _run(cycle, name: str) -> dict:
    if name == "conventional":
        result = simulate(cycle, ConventionalStrategy(), ConventionalPlant())
    else:
        kwargs = {"cycle": cycle} if name == "hybrid-mpc" else {}
        result = simulate(cycle, make_strategy(name, **kwargs), ParallelHybridPlant())
    s = result.summary
    return {
        "fuel_g": float(s["fuel_g"]),
        "delta_soc": float(s.get("delta_soc", float("nan"))),
        "mean_rpm": float(result.table["speed_rad_s"].mean() * RPM),
        "stalled": bool(s.get("stalled", False)),
    }


def physical_floor_g(cycle, plant: ParallelHybridPlant) -> tuple[float, float]:
    """The fuel no strategy can go below: the cycle's positive load energy at the engine map's
    best BSFC, less what a lossless ISG and battery could recuperate from its negative load;
    and that best BSFC (g/kWh) over the map's region inside the full-load curve."""
    speeds = np.linspace(plant.config.shaft.speed_min_rad_s, plant.config.shaft.speed_max_rad_s,
                         41)  # fmt: skip
    best = np.inf
    for w in speeds:
        torques = np.linspace(0.05, 1.0, 60) * float(plant.engine.max_torque_Nm(w))
        best = min(best, float(np.min(plant.engine.bsfc_g_kWh(np.full(60, w), torques))))
    load = cycle["load_power_W"].to_numpy(float) * plant.dt_s
    net_kWh = (np.clip(load, 0.0, None).sum() - np.clip(-load, 0.0, None).sum()) / 3.6e6
    return best * max(net_kWh, 0.0), best


def compute(number: int) -> dict:
    cycle = reference_cycle(number)
    out: dict = {"bound": {}}
    out["floor_g"], out["best_bsfc_g_kWh"] = physical_floor_g(cycle, ParallelHybridPlant())
    fine = None
    for label, (grid, n_speeds) in GRIDS.items():
        sol = solve_speed_dp(cycle, ParallelHybridPlant(), grid=grid, n_speeds=n_speeds)
        out["bound"][label] = {
            "fuel_g": sol.fuel_g, "soc_value_g": sol.soc_value_g,
            "mean_rpm": float(sol.speed_rad_s.mean() * RPM), "solve_s": sol.solve_time_s,
            "relaxed_steps": sol.relaxed_steps,
        }  # fmt: skip
        fine = sol
    plant = ParallelHybridPlant()
    replay = simulate(cycle, DpReplayStrategy(solution=fine.replay_plan(cycle, plant)), plant)
    out["replay"] = {
        "fuel_g": float(replay.summary["fuel_g"]),
        "delta_soc": float(replay.summary["delta_soc"]),
        "mean_rpm": float(replay.table["speed_rad_s"].mean() * RPM),
        "stalled": bool(replay.summary.get("stalled", False)),
    }
    out["runs"] = {name: _run(cycle, name) for name in STRATEGIES}
    out["plan_speed_rpm"] = (fine.speed_rad_s * RPM).tolist()
    out["plan_step_s"] = fine.grid.dt_s
    mpc = simulate(cycle, make_strategy("hybrid-mpc", cycle=cycle), ParallelHybridPlant())
    out["mpc_speed_rpm"] = (mpc.table["speed_rad_s"].to_numpy() * RPM)[::10].tolist()
    return out


def corrected(run: dict, lam: float) -> float:
    d = run["delta_soc"]
    return run["fuel_g"] - lam * d if np.isfinite(d) else run["fuel_g"]


def markdown(results: dict) -> str:
    rows, bound_rows = [], []
    for number, r in results.items():
        lam = r["bound"]["fine"]["soc_value_g"]
        bound = r["bound"]["fine"]["fuel_g"]
        replay = corrected(r["replay"], lam)
        for label, b in r["bound"].items():
            bound_rows.append([
                number, label, f"{b['fuel_g']:.2f}", f"{b['soc_value_g']:.0f}",
                f"{b['mean_rpm']:.0f}", b["relaxed_steps"], f"{b['solve_s']:.1f}",
            ])  # fmt: skip
        entries = [("optimum: bound (model, fine grid)", bound, r["bound"]["fine"]["mean_rpm"]),
                   ("optimum: replay", replay, r["replay"]["mean_rpm"])]  # fmt: skip
        entries += [(name, corrected(run, lam), run["mean_rpm"]) for name, run in r["runs"].items()]
        floor = r["floor_g"]
        for name, fuel, rpm in entries:
            rows.append([number, name, f"{fuel:.2f}", f"{100 * (fuel / bound - 1):+.2f} %",
                         f"{100 * (fuel / replay - 1):+.2f} %",
                         f"{100 * (fuel / floor - 1):+.1f} %", f"{rpm:.0f}"])  # fmt: skip
    return "\n\n".join(
        [
            "Fuel SoC-corrected with the bound's λ of the cycle (fine grid), one pass from SoC "
            "0.5. *vs floor*: above the physical floor, the cycle's net load energy (positive "
            "less what a lossless ISG and battery could recuperate) at the engine map's best "
            f"BSFC ({next(iter(results.values()))['best_bsfc_g_kWh']:.1f} g/kWh).",
            markdown_table(
                [
                    "cycle",
                    "run",
                    "fuel corr. [g]",
                    "vs bound",
                    "vs replay",
                    "vs floor",
                    "mean speed [rpm]",
                ],
                rows,
            ),
            "The bound at two grids (its convergence): model fuel, λ, mean speed of the plan, "
            "steps where no pair kept the ISG inside its limits, solve time.",
            markdown_table(
                [
                    "cycle",
                    "grid",
                    "model fuel [g]",
                    "λ [g/unit SoC]",
                    "mean speed [rpm]",
                    "relaxed steps",
                    "solve [s]",
                ],
                bound_rows,
            ),
            "![Speed of the optimum and of hybrid-mpc](img/optimum_speed.png)",
        ]
    )


def plot(results: dict, path: Path) -> None:
    fig, axes = plt.subplots(len(results), 1, figsize=(10, 2.2 * len(results)), sharey=True)
    for ax, (number, r) in zip(np.atleast_1d(axes), results.items(), strict=True):
        plan = np.asarray(r["plan_speed_rpm"])
        ax.step(np.arange(plan.size) * r["plan_step_s"], plan, where="post", lw=1,
                label="optimum (plan)")  # fmt: skip
        mpc = np.asarray(r["mpc_speed_rpm"])
        ax.plot(np.arange(mpc.size) * 0.1, mpc, lw=1, label="hybrid-mpc")
        ax.set_ylabel(f"ref. {number}\n[rpm]")
        ax.grid(True, alpha=0.3)
    np.atleast_1d(axes)[0].legend(loc="upper right", ncol=2)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.suptitle("Shaft speed: the speed-aware optimum's plan and hybrid-mpc")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    results = {}
    for number in CYCLES:
        print(f"reference cycle {number}", flush=True)
        config = {
            "cycle": number,
            "grids": {k: [g.dt_s, g.n_controls, n] for k, (g, n) in GRIDS.items()},
        }
        results[number] = cached_json(OUT, f"cycle{number}", args.force,
                                      lambda n=number: compute(n), config)  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    plot(results, OUT / "optimum_speed.png")
    body = markdown(results)
    write_results_page("optimum", "The speed-aware offline optimum", body,
                       "python experiments/exp_optimum.py", [OUT / "optimum_speed.png"],
                       commits_of(results))  # fmt: skip
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
