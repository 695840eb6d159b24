"""Experiment: the Table 5.3 analog: every strategy and the offline optimum on the four
reference cycles, ten repetitions back to back, one SoC correction.

Per reference cycle (``nrmm.cycles.reference_cycle(1..4)``), one table of ten repetitions,
*identical* (the dissertation's test) or *varied* (``--variation varied``:
:func:`nrmm.cycles.vary_repetitions`, ±10 % durations, ±15 % load, operator pauses, load noise;
the tables of ``exp_cycle_detection.py``'s part 4). The rows (``_master_runs.STRATEGIES``):

- ``conventional``: the engine alone under the speed governor;
- ``hybrid-rule`` and ``ecms`` (the baselines, their shipped tunings);
- ``hybrid-mpc`` with the dissertation's tracking master cost (eq. 4.50) at Q_m = 10 and 0.1
  with cycle detection (CD), and at Q_m = 10 with cycle detection off (the master's forecast
  is then the measured load held: persistence);
- ``hybrid-mpc`` with the economic master cost (the shipped default), CD on and off, with
  the Bayesian load prediction as well (trained on a one-hour operating session, seed 1), and
  with section 5.2.2's constant ICE torque-rate limit (1000 N·m/s, ``phlegmatisation =
  "constant"``) instead of the testbed's 500 → 1500 N·m/s rule;
- the offline optimum: the speed-aware DP over the whole table (its model fuel a lower bound;
  default grid, the convergence in ``exp_optimum.py``) and its plan replayed in the closed
  loop (a feasible run).

**One SoC correction.** Every fuel is corrected with the optimum's marginal value of charge λ
on that table: ``m − λ ΔSoC`` (per cycle: the run's totals over the ten repetitions). Rows with
|ΔSoC| > 0.05 % per cycle are marked ``*`` (discharge) or ``•`` (charge), as in Table 5.3.
*Floor*: the table's net load energy at the engine map's best BSFC (``exp_optimum.py``).

Results are cached per (cycle, variation, row) under ``results/experiments/master/``; two
processes by default (``--workers``). The page is ``docs/results/master.md``
(``master-varied.md`` for the varied repetitions); the per-cycle table also goes to
``results/experiments/master/table_<variation>.json`` (read by ``tools/update_readme.py``).

Run: ``python experiments/exp_master.py [--variation identical|varied] [--cycles 1 2 3 4]
[--workers 2] [--force]`` (about 15 min of CPU per variation).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _cache import cached_json, commits_of
from _cycle_detection_varied import REPETITIONS
from _master_runs import STRATEGIES, duty_table, run_optimum, run_strategy
from _master_summary import findings
from _results import markdown_table, write_results_page
from exp_optimum import physical_floor_g

from nrmm.powertrain import ParallelHybridPlant

OUT = Path("results/experiments/master")
OPTIMUM = "optimum"
REPLAY, BOUND = "optimum: replay", "optimum: bound (model)"
STEP_TIMES = ("master_cpu_ms_p50", "master_cpu_ms_p99", "slave_step_ms_p99")


def _job(number: int, variation: str, label: str, force: bool) -> dict:
    config = {"cycle": number, "variation": variation, "row": label, "repetitions": REPETITIONS}
    key = f"ref{number}_{variation}_{label}".replace(" ", "_").replace(",", "").replace(":", "")
    if label == OPTIMUM:
        return cached_json(OUT, key, force, lambda: run_optimum(number, variation), config)
    return cached_json(OUT, key, force, lambda: run_strategy(number, variation, label), config)


def compute(cycles: list[int], variation: str, workers: int, force: bool) -> dict:
    """Every (cycle, row) job, in a pool of ``workers`` processes, each cached on its own."""
    jobs = [(n, label) for n in cycles for label in (OPTIMUM, *STRATEGIES)]
    results: dict[int, dict] = {n: {} for n in cycles}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {job: pool.submit(_job, *job[:1], variation, job[1], force) for job in jobs}
        for i, ((number, label), future) in enumerate(futures.items(), 1):
            results[number][label] = future.result()
            print(f"[{i}/{len(jobs)}] reference-{number}: {label}", flush=True)
    return results


def per_cycle(results: dict, variation: str) -> dict:
    """Per cycle and row: the figures per repetition, fuel corrected with the optimum's λ."""
    table: dict[int, dict] = {}
    for number, rows in results.items():
        opt = rows[OPTIMUM]
        lam = opt["bound"]["soc_value_g"]
        floor, _ = physical_floor_g(duty_table(number, variation), ParallelHybridPlant())
        out = {"_lambda": lam, "_floor": floor / REPETITIONS, "_bound": opt["bound"]}
        for label, run in [*((k, rows[k]) for k in STRATEGIES), (REPLAY, opt["replay"])]:
            r = {k: v / REPETITIONS if isinstance(v, float) and k.endswith("_g") else v
                 for k, v in run.items()}  # fmt: skip
            r["delta_soc_per_cycle"] = run["delta_soc"] / REPETITIONS
            r["fuel_corrected_g"] = (run["fuel_g"] - lam * run["delta_soc"]) / REPETITIONS
            r["time_speed_below_min_s"] = run["time_speed_below_min_s"] / REPETITIONS
            out[label] = r
        out[BOUND] = {"fuel_corrected_g": opt["bound"]["fuel_g"] / REPETITIONS,
                      "mean_speed_rpm": opt["bound"]["mean_speed_rpm"]}  # fmt: skip
        table[number] = out
    return table


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (a / b - 1.0):+.1f}"


def _mark(r: dict) -> str:
    d = r.get("delta_soc_per_cycle", 0.0)
    return "*" if d < -0.0005 else ("•" if d > 0.0005 else "")


def _row_labels() -> list[str]:
    return [*STRATEGIES, REPLAY, BOUND]


def relative_table(table: dict) -> str:
    """Changes vs conventional and the distances to the optimum, % per cycle."""
    rows = []
    for number, t in table.items():
        c, replay, bound = t["conventional"], t[REPLAY], t[BOUND]
        for label in _row_labels():
            r = t[label]
            fuel = r["fuel_corrected_g"]
            emis = [
                _pct(r[k], c[k]) if k in r else "–" for k in ("co_g", "hc_g", "nox_g", "soot_g")
            ]
            rows.append([
                number, label, f"{_pct(fuel, c['fuel_corrected_g'])}{_mark(r)}",
                _pct(fuel, replay["fuel_corrected_g"]), _pct(fuel, bound["fuel_corrected_g"]),
                _pct(fuel, t["_floor"]), *emis,
                f"{100 * r['delta_soc_per_cycle']:+.3f}" if "delta_soc_per_cycle" in r else "–",
                f"{r['mean_speed_rpm']:.0f}",
                f"{r['eec_share']:.2f}" if "eec_share" in r else "–",
                f"{r['time_speed_below_min_s']:.2f}" if "eec_share" in r else "–",
                _stall(r),
            ])  # fmt: skip
    header = ["cycle", "row", "fuel corr. vs conv.", "vs replay", "vs bound", "vs floor", "CO",
              "HC", "NOx", "soot", "ΔSoC/cycle %", "mean rpm", "EEC", "below ω_min s/cycle",
              "stall"]  # fmt: skip
    return markdown_table(header, rows)


def _stall(r: dict) -> str:
    if "stalled" not in r:
        return "–"
    return f"at {r['stall_time_s']:.1f} s" if r["stalled"] else "no"


def absolute_table(table: dict) -> str:
    """Absolute figures per cycle and the controllers' step times and fallbacks."""
    rows = []
    for number, t in table.items():
        for label in [*STRATEGIES, REPLAY]:
            r = t[label]
            ms = [f"{r[k]:.2f}" if k in r else "–" for k in STEP_TIMES]
            rows.append([
                number, label, f"{r['fuel_g']:.1f}", f"{r['fuel_corrected_g']:.1f}",
                f"{r['co_g']:.3f}", f"{r['hc_g']:.3f}", f"{r['nox_g']:.2f}", f"{r['soot_g']:.4f}",
                f"{r['min_speed_rpm']:.0f}", *ms,
                int(r.get("fallback_count", 0)) + int(r.get("master_fallback_count", 0)),
            ])  # fmt: skip
    header = ["cycle", "row", "fuel g", "fuel corr. g", "CO g", "HC g", "NOx g", "soot g",
              "min rpm", "master CPU p50 ms", "master CPU p99 ms", "slave p99 ms",
              "fallbacks"]  # fmt: skip
    return markdown_table(header, rows)


def optimum_table(table: dict) -> str:
    rows = [
        [n, f"{t['_bound']['fuel_g'] / REPETITIONS:.2f}", f"{t['_lambda']:.0f}",
         f"{t['_bound']['mean_speed_rpm']:.0f}", t["_bound"]["relaxed_steps"],
         f"{t['_bound']['solve_cpu_s']:.0f}", f"{t['_floor']:.1f}"]
        for n, t in table.items()
    ]  # fmt: skip
    header = ["cycle", "bound g/cycle", "λ g/unit SoC", "plan mean rpm", "relaxed steps",
              "solve CPU s", "floor g/cycle"]  # fmt: skip
    return markdown_table(header, rows)


def plot(table: dict, path: Path) -> None:
    """Corrected fuel vs conventional per cycle and row (bars)."""
    labels = [label for label in _row_labels() if label != "conventional"]
    fig, ax = plt.subplots(figsize=(11, 5.0))
    width = 0.8 / len(labels)
    for j, label in enumerate(labels):
        values = [100 * (t[label]["fuel_corrected_g"] / t["conventional"]["fuel_corrected_g"] - 1)
                  for t in table.values()]  # fmt: skip
        ax.bar(np.arange(len(table)) + (j - len(labels) / 2 + 0.5) * width, values, width,
               label=label)  # fmt: skip
    ax.set_xticks(np.arange(len(table)), [f"reference {n}" for n in table])
    ax.set_ylabel("SoC-corrected fuel vs conventional [%]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(table: dict, variation: str, figure: str) -> str:
    what = "identical" if variation == "identical" else "varied (`nrmm.cycles.vary_repetitions`)"
    return "\n\n".join([
        f"Ten {what} repetitions of each reference cycle back to back, one closed loop over "
        "the whole table. Per cycle: the run's totals over ten. Fuel SoC-corrected with the "
        "offline optimum's marginal value of charge λ on that table (`m − λ ΔSoC`); "
        "* discharge, • charge (|ΔSoC| > 0.05 % per cycle). *vs replay / vs bound*: against "
        "the optimum's feasible replay and its model fuel (a lower bound); *vs floor*: the net "
        "load energy at the map's best BSFC. Emissions uncorrected, vs conventional. CD: cycle "
        "detection (off: persistence); LP: the Bayesian load prediction.",
        "## Findings", findings(table, REPLAY, BOUND),
        "## Changes against the conventional machine, % per cycle", relative_table(table),
        f"![SoC-corrected fuel against conventional](img/{figure})",
        "## Absolute figures per cycle", absolute_table(table),
        "## The offline optimum", optimum_table(table),
    ])  # fmt: skip


def cmd_of(args: argparse.Namespace) -> str:
    """The command line that reproduces the page."""
    cmd = "python experiments/exp_master.py"
    if args.variation != "identical":
        cmd += f" --variation {args.variation}"
    if args.cycles != [1, 2, 3, 4]:
        cmd += " --cycles " + " ".join(map(str, args.cycles))
    return cmd


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variation", choices=("identical", "varied"), default="identical")
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    results = compute(args.cycles, args.variation, args.workers, args.force)
    table = per_cycle(results, args.variation)
    summary = {"command": cmd_of(args), "commits": commits_of(results), "table": table}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"table_{args.variation}.json").write_text(json.dumps(summary, indent=1))
    slug = "master" if args.variation == "identical" else "master-varied"
    if args.cycles != [1, 2, 3, 4]:
        slug += "-cycles-" + "-".join(map(str, args.cycles))
    cmd = cmd_of(args)
    figure = OUT / f"{slug.replace('-', '_')}_fuel.png"
    plot(table, figure)
    title = f"The Table 5.3 analog: every strategy and the optimum, {args.variation} repetitions"
    body = markdown(table, args.variation, figure.name)
    page = write_results_page(slug, title, body, cmd, [figure], commits_of(results))
    print(body)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
