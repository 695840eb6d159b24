"""Experiment: the baselines and the offline optimum on the four reference cycles.

Per reference cycle (``--repeat`` repetitions back to back, SoC 0.5 at the start), five runs on
the same plant and the same emission evaluation:

* ``conventional``: engine only on the ECU governor;
* ``hybrid-rule``: the rule supervisor + slave MPC;
* ``ecms``: :class:`nrmm.control.EcmsStrategy` (s0 = 2.6, k_p = 20, through the slave MPC);
* ``dp@ecms``: the DP optimum on the ECMS run's speed trajectory, replayed in the 10 ms loop;
* ``dp@rule``: the DP optimum on the hybrid-rule run's speed trajectory, replayed.

Besides fuel, soot, NOx and SoC, each run reports the share of samples in which the ICE torque
set-point rises at the phlegmatisation limit (500 N·m/s or more), a measure of transient load.

**Fair ΔSoC correction.** A run that ends with less charge has borrowed fuel from the battery.
Each run's fuel is corrected to ΔSoC = 0 with the marginal value of charge of *that cycle* from
the DP, λ = −∂V_0/∂SoC (g of fuel per unit SoC; the rate at which the offline optimum itself
trades charge for fuel), ``fuel_corr = fuel − λ ΔSoC``. λ of the DP on the ECMS speed is used for
conventional, ECMS and dp@ecms, λ of the DP on the rule's speed for hybrid-rule and dp@rule. A
check of the correction: ECMS with s0 = 2.3 / 2.5 / 2.7 on cycle 1 ends at different SoC but
should give the same corrected fuel (part ``s0-sweep``). The chain-efficiency credit of
``exp_slave.py`` (8.8 Ah · 630 V per unit SoC, 0.36 fuel-to-battery) is given for comparison.

Caches one JSON per cycle in ``results/experiments/baselines/`` (keyed by settings and code
version; rerun with ``--force``) and writes the results page ``docs/results/baselines.md``
(tables) with ``baselines_cycle1.png`` (ICE torque and SoC on cycle 1).

Run: ``python experiments/exp_baselines.py [--repeat 3] [--cycles 1 2 3 4] [--force]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from _cache import cached_json, commits_of
from _results import write_results_page

from nrmm.control import (
    DpGrid,
    make_strategy,
    solve_dp,
)
from nrmm.control.strategies.dp import dp_problem_from_run
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.simulation import simulate

OUT = Path("results/experiments/baselines")
RPM = 60.0 / (2.0 * math.pi)
CHAIN_EFFICIENCY = 0.36  # as exp_slave.py: fuel -> shaft (~0.40) -> battery (~0.9)
PHLEGMATISATION_NM_PER_SAMPLE = 500.0 * 0.01 * (1.0 - 1e-6)  # base rise limit per 10 ms
KEYS = (
    "fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "mean_speed_rpm", "eec_share", "stalled",
    "time_speed_below_min_s", "realtime_factor",
)  # fmt: skip


def _record(result, n_repeats: int) -> dict:
    s = result.summary
    out = {k: s[k] for k in KEYS}
    soc = result.table["soc"].to_numpy()
    has_soc = bool(np.isfinite(soc).any())
    out["soc_start"] = float(soc[0]) if has_soc else math.nan
    out["soc_end"] = float(result.table["soc"].iloc[-1]) if has_soc else math.nan
    out["total_delta_soc"] = float(s["total_delta_soc"]) if has_soc else 0.0
    out["delta_soc_per_cycle"] = out["total_delta_soc"] / n_repeats
    out["fallback_count"] = int(s.get("fallback_count", 0))
    out["controller_step_ms_p50"] = s.get("controller_step_ms_p50", math.nan)
    rise = np.diff(result.table["torque_ice_set_Nm"].to_numpy())
    out["ice_rate_limited_share"] = float(np.mean(rise >= PHLEGMATISATION_NM_PER_SAMPLE))
    return out


def _dp(plant, reference, cycle, n_repeats: int, grid: DpGrid) -> tuple[dict, dict, object]:
    strategy = make_strategy("dp", plant=plant, reference_run=reference, grid=grid)
    sol = strategy.solution
    problem = sol.problem
    replay = simulate(cycle, strategy, plant, n_repeats)
    model = {
        "fuel_g_per_cycle": sol.fuel_g / n_repeats,
        "soc_value_g": sol.soc_value_g,
        "soc_end_model": float(sol.soc[-1]),
        "relaxed_steps": sol.relaxed_steps,
        "solve_time_s": sol.solve_time_s,
        "n_steps": len(sol.torque_ice_Nm),
        "replay_speed_rmse_rad_s": float(
            np.sqrt(np.mean((replay.table["speed_rad_s"].to_numpy() - problem.speed_rad_s) ** 2))
        ),
        "replay_soc_max_error": float(
            np.max(np.abs(replay.table["soc"].to_numpy() - sol.sample_soc()))
        ),
    }
    return model, _record(replay, n_repeats), (sol, replay)


def _correct(runs: dict, lam: dict, plant) -> None:
    e_batt_J = plant.config.battery.capacity_Ah * 3600.0 * 630.0
    lhv = plant.config.engine.fuel_lhv_J_g
    for name, r in runs.items():
        ref = "rule" if name in ("hybrid-rule", "dp@rule") else "ecms"
        r["fuel_corrected_g"] = r["fuel_g"] - lam[ref] * r["delta_soc_per_cycle"]
        r["fuel_corrected_chain_g"] = r["fuel_g"] - r["delta_soc_per_cycle"] * e_batt_J / (
            lhv * CHAIN_EFFICIENCY
        )
        r["lambda_used_g"] = lam[ref]


def run_cycle(number: int, n_repeats: int, grid: DpGrid, keep: dict | None = None) -> dict:
    plant = ParallelHybridPlant()
    conventional = ConventionalPlant(engine=plant.engine)
    cycle = reference_cycle(number)
    runs: dict = {}
    runs["conventional"] = _record(
        simulate(cycle, make_strategy("conventional"), conventional, n_repeats), n_repeats
    )
    rule = simulate(cycle, make_strategy("hybrid-rule"), plant, n_repeats)
    runs["hybrid-rule"] = _record(rule, n_repeats)
    ecms = simulate(cycle, make_strategy("ecms"), plant, n_repeats)
    runs["ecms"] = _record(ecms, n_repeats)
    dp: dict = {}
    dp["ecms"], runs["dp@ecms"], ecms_pair = _dp(plant, ecms, cycle, n_repeats, grid)
    dp["rule"], runs["dp@rule"], _ = _dp(plant, rule, cycle, n_repeats, grid)
    lam = {k: v["soc_value_g"] for k, v in dp.items()}
    _correct(runs, lam, plant)
    if keep is not None:
        keep.update(ecms=ecms, rule=rule, dp=ecms_pair)
    v0 = plant.pack.open_circuit_voltage_V(plant.pack.initial_state())
    s_lambda = (
        lam["ecms"]
        * plant.config.engine.fuel_lhv_J_g
        / (plant.config.battery.capacity_Ah * 3600.0 * v0)
    )
    return {
        "cycle": number,
        "n_repeats": n_repeats,
        "duration_s": len(cycle) * 0.01,
        "grid": grid.__dict__,
        "runs": runs,
        "dp": dp,
        "equivalence_factor_from_lambda": s_lambda,
    }


def s0_sweep(n_repeats: int, grid: DpGrid) -> dict:
    plant = ParallelHybridPlant()
    cycle = reference_cycle(1)
    rows, lam = [], None
    for s0 in (2.3, 2.5, 2.7):
        result = simulate(cycle, make_strategy("ecms", s0=s0), plant, n_repeats)
        if lam is None:
            sol = solve_dp(dp_problem_from_run(result.table, plant), plant, 0.5, grid=grid)
            lam = sol.soc_value_g
        r = _record(result, n_repeats)
        r["s0"] = s0
        r["fuel_corrected_g"] = r["fuel_g"] - lam * r["delta_soc_per_cycle"]
        rows.append(r)
    return {"cycle": 1, "n_repeats": n_repeats, "soc_value_g": lam, "rows": rows}


def markdown(results: list[dict], sweep: dict) -> str:
    n = results[0]["n_repeats"]
    lines = [
        f"Fuel and emissions per cycle (mean of {n} repetitions back to back, SoC 0.5 at the "
        "start, soot at k_tr = 1). Corrected fuel = fuel − λ ΔSoC (λ from the DP of that "
        "cycle); Δ vs conv. compares corrected fuel with the conventional machine's.",
        "",
        "| cycle | strategy | fuel g | fuel corr. g | Δ vs conv. | soot g | NOx g | SoC start → "
        "end (all reps) | mean speed rpm | EEC share | ICE rise at limit | fallbacks |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        conv = res["runs"]["conventional"]["fuel_corrected_g"]
        for name, r in res["runs"].items():
            soc = (
                "–" if math.isnan(r["soc_start"]) else f"{r['soc_start']:.3f} → {r['soc_end']:.4f}"
            )
            lines.append(
                f"| {res['cycle']} | {name} | {r['fuel_g']:.1f} | {r['fuel_corrected_g']:.1f} | "
                f"{100 * (r['fuel_corrected_g'] / conv - 1):+.1f} % | {r['soot_g']:.3f} | "
                f"{r['nox_g']:.1f} | {soc} | {r['mean_speed_rpm']:.0f} | {r['eec_share']:.2f} | "
                f"{100 * r['ice_rate_limited_share']:.0f} % | {r['fallback_count']} |"
            )
    lines += [
        "",
        "The DP itself (model fuel per cycle, its marginal value of charge λ, solve time, how "
        "the replay follows it):",
        "",
        "| cycle | speed of | DP model fuel g | replay fuel corr. g | λ g/unit SoC | s from λ | "
        "DP steps | solve s | replay speed RMSE rad/s | replay max SoC error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        for ref, d in res["dp"].items():
            replay = res["runs"][f"dp@{ref}"]
            s_l = res["equivalence_factor_from_lambda"] if ref == "ecms" else math.nan
            lines.append(
                f"| {res['cycle']} | {ref} | {d['fuel_g_per_cycle']:.1f} | "
                f"{replay['fuel_corrected_g']:.1f} | {d['soc_value_g']:.0f} | "
                f"{'–' if math.isnan(s_l) else f'{s_l:.2f}'} | {d['n_steps']} | "
                f"{d['solve_time_s']:.1f} | {d['replay_speed_rmse_rad_s']:.2f} | "
                f"{d['replay_soc_max_error']:.4f} |"
            )
    lines += [
        "",
        f"Check of the ΔSoC correction: ECMS with three s0 on cycle 1 ({sweep['n_repeats']} "
        f"repetitions, λ = {sweep['soc_value_g']:.0f} g per unit SoC):",
        "",
        "| s0 | fuel g | ΔSoC per cycle | fuel corr. g |",
        "|---|---|---|---|",
    ]
    for r in sweep["rows"]:
        lines.append(
            f"| {r['s0']:.1f} | {r['fuel_g']:.1f} | {r['delta_soc_per_cycle']:+.4f} | "
            f"{r['fuel_corrected_g']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def plot_cycle1(keep: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sol, replay = keep["dp"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, result in (("hybrid-rule", keep["rule"]), ("ecms", keep["ecms"])):
        t = result.table
        ax1.plot(t["time_s"], t["torque_ice_Nm"], lw=0.8, label=label)
        ax2.plot(t["time_s"], t["soc"], lw=0.8, label=label)
    t = replay.table
    ax1.plot(t["time_s"], t["torque_ice_Nm"], lw=0.8, label="dp@ecms (replay)")
    ax1.step(sol.step_time_s, sol.torque_ice_Nm, where="post", lw=0.8, ls="--",
             label="dp@ecms (DP plan)")  # fmt: skip
    ax2.plot(t["time_s"], t["soc"], lw=0.8, label="dp@ecms (replay)")
    ax2.plot(np.arange(len(sol.soc)) * sol.grid.dt_s, sol.soc, lw=0.8, ls="--",
             label="dp@ecms (DP plan)")  # fmt: skip
    ax1.set_ylabel("ICE torque N·m")
    ax2.set_ylabel("SoC")
    ax2.set_xlabel("time s")
    ax1.legend(fontsize=7, ncol=2)
    ax1.set_title("Reference cycle 1: ICE torque and SoC of the baselines and the DP optimum")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--dt", type=float, default=0.5, help="DP step in s")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    grid = DpGrid(dt_s=args.dt)
    figure = OUT / "baselines_cycle1.png"
    results: list[dict] = []
    keep: dict = {}
    for number in args.cycles:
        print(f"reference cycle {number}", flush=True)
        store = keep if number == 1 else None
        name = f"cycle{number}-r{args.repeat}-dt{args.dt:g}"
        config = {"stage": "cycle", "cycle": number, "n_repeats": args.repeat, "grid": str(grid)}

        def compute(n: int = number, s: dict | None = store) -> dict:
            return run_cycle(n, args.repeat, grid, s)

        force = args.force or (number == 1 and not figure.exists())
        results.append(cached_json(OUT, name, force, compute, config))
        if keep:
            plot_cycle1(keep, figure)
            keep = {}
            print(f"wrote {figure}")
    print("s0 sweep (cycle 1)", flush=True)
    sweep = cached_json(
        OUT,
        f"s0-sweep-r{args.repeat}",
        args.force,
        lambda: s0_sweep(args.repeat, grid),
        {"stage": "s0-sweep", "n_repeats": args.repeat, "grid": str(grid)},
    )
    text = markdown(results, sweep)
    (OUT / "baselines.md").write_text(text)
    figures = [figure] if 1 in args.cycles and figure.exists() else []
    body = text + "".join(
        "\n![Reference cycle 1: ICE torque and SoC of hybrid-rule, ECMS and the DP optimum "
        "(plan and replay)](img/baselines_cycle1.png)\n"
        for _ in figures
    )
    page = write_results_page(
        "baselines",
        "Baselines: ECMS and the offline optimum (DP)",
        body,
        "python experiments/exp_baselines.py "
        f"--repeat {args.repeat} --cycles {' '.join(map(str, args.cycles))} --dt {args.dt:g}",
        figures=figures,
        computed_at=commits_of([results, sweep]),
    )
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
