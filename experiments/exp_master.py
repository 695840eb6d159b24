"""Experiment: the master MPC (section 4.3.5) on the four reference cycles: a Table 5.3 analog.

Strategies, each on ``nrmm.cycles.reference_cycle(1..4)`` repeated ``--repeat`` times back to
back (default 3) on the shipped plant:

- ``conventional``: the engine alone under the speed governor;
- ``hybrid-rule``: the rule stand-in feeding the slave MPC (no load prediction);
- ``hybrid-mpc known Q_m``: master + slave MPC, Z_CD = the exact future of the cycle
  (``KnownCycleForecaster``, periodic: the perfect-prediction upper bound);
- ``hybrid-mpc persistence Q_m``: master + slave MPC, Z_CD = the last measured load held;
- ``hybrid-mpc cycle-detection Q_m``: master + slave MPC, Z_CD from the online cycle detection
  (``nrmm.control.forecast.cycle_detection.CycleDetector``, default parameters): it needs about two
  cycles before it detects one, so with few repetitions it runs on its fallback (the mean load);

for ``Q_m`` in ``--q`` (default 10 and 0.1, Table 5.1), with the dissertation's tracking cost
(eq. 4.50; the economic cost is compared in ``exp_economic.py``). No short-term load prediction
anywhere.

**SoC correction.** A hybrid run that ends with less charge than it started with has borrowed
energy. The stored energy ``ΔE = ΔSoC · Q_c · V_0(SoC_dmd)`` is converted to fuel at the run's
own engine efficiency ``η_ice = W_ice / (m_fuel · LHV)`` and an electrical chain efficiency
``η_el = 0.88`` (ISG + inverter ≈ 0.91 on the shipped map around 60-120 kW, times a battery
charge efficiency ≈ 0.97; an assumption): ``m_corr = m_fuel − ΔE / (LHV · η_ice · η_el)``.
A discharge (ΔSoC < 0) therefore *adds* fuel. Runs with ``|ΔSoC| > 0.05 %`` per cycle are marked
``*`` (discharge) or ``•`` (charge), as Table 5.3 does; the uncorrected figures are kept too.

Results are cached per (cycle, strategy) under ``results/experiments/master/`` (JSON, keyed by
settings and code version; rerun with ``--force``); the tables go into the results page
``docs/results/master.md`` (``master-q<..>-x<repeat>.md`` for other settings).

Run: ``python experiments/exp_master.py [--repeat 3] [--cycles 1 2 3 4] [--q 10 0.1]
[--forecasters known persistence cycle-detection] [--force]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from _cache import cached_json, commits_of
from _results import write_results_page

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.powertrain.pack import PackState
from nrmm.simulation import simulate

OUT = Path("results/experiments/master")
ETA_EL = 0.88  # assumption: ISG + inverter (~0.91) x battery charge (~0.97)
KEYS = (
    "fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "mean_speed_rpm", "stalled", "eec_share",
    "engine_work_J", "time_speed_below_min_s", "realtime_factor", "wall_clock_s",
)  # fmt: skip
CONTROLLER_KEYS = (
    "fallback_count", "master_fallback_count", "master_steps", "master_step_ms_p50",
    "master_step_ms_p99", "master_cpu_ms_p50", "master_cpu_ms_p99",
    "master_outer_iterations_mean", "master_outer_converged_share",
    "master_inner_converged_share", "controller_step_ms_p50", "slave_step_ms_p99",
)  # fmt: skip


def _strategy(name: str, cycle):
    if name in ("conventional", "hybrid-rule"):
        return make_strategy(name)
    _, kind, q = name.split()  # "hybrid-mpc <forecaster> <Q_m>"
    return make_strategy("hybrid-mpc", forecaster=kind, cycle=cycle, q_m=float(q), cost="tracking")


def run(number: int, name: str, n_repeats: int) -> dict:
    """One strategy on one reference cycle (the summary averages the repetitions)."""
    cycle = reference_cycle(number)
    hybrid = ParallelHybridPlant()
    plant = ConventionalPlant(engine=hybrid.engine) if name == "conventional" else hybrid
    result = simulate(cycle, _strategy(name, cycle), plant, n_repeats)
    s = result.summary
    out = {k: s[k] for k in KEYS}
    out.update({k: s[k] for k in CONTROLLER_KEYS if k in s})
    out["n_repeats"] = n_repeats
    if plant.has_battery:
        soc = result.table["soc"].to_numpy()
        out["soc_start"], out["soc_end"] = float(soc[0]), float(soc[-1])
        out.update(_soc_correction(hybrid, s, float(soc[-1] - soc[0]), n_repeats))
    else:
        out["fuel_corrected_g"] = s["fuel_g"]
    return out


def _soc_correction(plant, s: dict, delta_soc: float, n_repeats: int) -> dict:
    """Fuel per cycle corrected for the net ΔSoC of the run (module docstring)."""
    b = plant.config.battery
    v0 = plant.pack.open_circuit_voltage_V(PackState(0.5, b.initial_degC))
    lhv = plant.config.engine.fuel_lhv_J_g
    eta_ice = s["engine_work_J"] / (s["fuel_g"] * lhv) if s["fuel_g"] > 0 else math.nan
    energy_J = delta_soc * b.capacity_Ah * 3600.0 * v0 / n_repeats  # per cycle
    return {
        "delta_soc_per_cycle": delta_soc / n_repeats,
        "eta_ice": eta_ice,
        "fuel_corrected_g": s["fuel_g"] - energy_J / (lhv * eta_ice * ETA_EL),
    }


def _mark(r: dict) -> str:
    d = r.get("delta_soc_per_cycle", 0.0)
    return "*" if d < -0.0005 else ("•" if d > 0.0005 else "")


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (a / b - 1.0):+.1f}"


def markdown(results: dict, names: list[str], cmd: str) -> str:
    """Table 5.3 analog (changes vs conventional) and the absolute figures."""
    lines = [
        f"Changes vs conventional, % per cycle (`{cmd}`); * discharge, • charge "
        "(|ΔSoC| > 0.05 % per cycle).",
        "",
        "| cycle | strategy | fuel | fuel SoC-corr. | CO | HC | NOx | soot | ΔSoC/cycle % "
        "| SoC start → end | mean rpm | EEC | stalls | master p50/p99 ms | outer conv. |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for number in sorted(results):
        rows = results[number]
        c = rows["conventional"]
        for name in names:
            if name == "conventional":
                continue
            r = rows[name]
            m = _mark(r)
            master = (
                f"{r['master_step_ms_p50']:.1f} / {r['master_step_ms_p99']:.1f}"
                if "master_step_ms_p50" in r
                else "–"
            )
            conv = (
                f"{r['master_outer_converged_share']:.2f}"
                if "master_outer_converged_share" in r
                else "–"
            )
            lines.append(
                f"| {number} | {name} | {_pct(r['fuel_g'], c['fuel_g'])}{m} | "
                f"{_pct(r['fuel_corrected_g'], c['fuel_g'])} | {_pct(r['co_g'], c['co_g'])} | "
                f"{_pct(r['hc_g'], c['hc_g'])} | {_pct(r['nox_g'], c['nox_g'])} | "
                f"{_pct(r['soot_g'], c['soot_g'])} | {100 * r['delta_soc_per_cycle']:+.3f} | "
                f"{r['soc_start']:.3f} → {r['soc_end']:.3f} | {r['mean_speed_rpm']:.0f} | "
                f"{r['eec_share']:.2f} | {int(r['stalled'])} | {master} | {conv} |"
            )
    lines += ["", "Absolute figures per cycle (g):", ""]
    lines.append("| cycle | strategy | fuel | fuel SoC-corr. | CO | HC | NOx | soot | mean rpm |")
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for number in sorted(results):
        for name in names:
            r = results[number][name]
            lines.append(
                f"| {number} | {name} | {r['fuel_g']:.1f} | {r['fuel_corrected_g']:.1f} | "
                f"{r['co_g']:.3f} | {r['hc_g']:.3f} | {r['nox_g']:.2f} | {r['soot_g']:.4f} | "
                f"{r['mean_speed_rpm']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--q", type=float, nargs="+", default=[10.0, 0.1])
    parser.add_argument(
        "--forecasters", nargs="+", default=["known", "persistence", "cycle-detection"]
    )
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    names = ["conventional", "hybrid-rule"]
    for q in args.q:
        names += [f"hybrid-mpc {f} {q:g}" for f in args.forecasters]
    results: dict[int, dict] = {}
    for number in args.cycles:
        results[number] = {}
        for name in names:
            key = f"ref{number}_{name.replace(' ', '_')}_x{args.repeat}"
            print(f"reference-{number}: {name}", flush=True)
            config = {"cycle": number, "strategy": name, "n_repeats": args.repeat}
            results[number][name] = cached_json(
                OUT, key, args.force, lambda n=number, s=name: run(n, s, args.repeat), config
            )
    default = args.cycles == [1, 2, 3, 4] and args.q == [10.0, 0.1]
    cmd = f"python experiments/exp_master.py --repeat {args.repeat}"
    if not default:
        cmd += " --cycles " + " ".join(map(str, args.cycles))
        cmd += " --q " + " ".join(f"{q:g}" for q in args.q)
    if args.forecasters != ["known", "persistence", "cycle-detection"]:
        cmd += " --forecasters " + " ".join(args.forecasters)
    text = markdown(results, names, cmd)
    label = "" if default else "_q" + "_".join(f"{q:g}" for q in args.q)
    (OUT / f"master{label}_x{args.repeat}.md").write_text(text)
    slug = "master"  # the page of the default settings; other settings get their own page
    if not (default and args.repeat == 3):
        slug += "-cycles-" + "-".join(map(str, args.cycles)) + label + f"-x{args.repeat}"
    page = write_results_page(
        slug.replace("_", "-").replace(".", "p"),
        f"Master MPC on the reference cycles ({args.repeat} repetitions): a Table 5.3 analog",
        text,
        cmd,
        computed_at=commits_of(results),
    )
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
