"""Experiment: the economic master over ten repetitions: its SoC weight along the horizon and
its move weight.

Over one repetition the economic master ends near SoC_dmd; over ten, with the plan deferring the
recharge its terminal term asks for, the SoC settles 1-3 %-points low. This experiment chooses
the weight ``Q_S`` on the SoC deviation along the horizon (``MasterMpcParameters.soc_weight_g``,
g per (% SoC)² and second; module ``nrmm.control.mpc.master_economic``) on generated *training*
cycles and checks the choice on held-out ones:

1. **training**: ``generate_cycle`` (90 s; types y, v, load-carry; seeds 21 and 22), each
   repeated ten times back to back; the economic master (cycle detection) at Q_S = 0 (before),
   0.03, 0.1, 0.3 and 1, ``hybrid-rule`` and ECMS;
2. **held-out**: the same on seeds 601 and 602 (never used for the choice), Q_S = 0 and the
   chosen value, and the shipped default R_e whatever the choice;
3. the **move weight** R_e on the ICE torque moves (``move_weight_g``, g per (N·m)²) the same
   way, at the default Q_S: 1e-6 (before), 3e-6, 1e-5, 3e-5 on the training tables, the
   chosen one against 1e-6 on the held-out ones.

Fuel per repetition, SoC-corrected with the marginal value of charge λ of the speed-aware offline
optimum on that very table (``m − λ ΔSoC``; its model fuel a lower bound, shown too). The choice:
the smallest summed corrected fuel over the training tables.

Results cached per (table, row) under ``results/experiments/economic_repeated/``; two processes
(``--workers``). Page: ``docs/results/economic-repeated.md``.

Run: ``python experiments/exp_economic_repeated.py [--workers 2] [--force]`` (about 20 min on
two processes).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.mpc.master_parameters import MasterMpcParameters
from nrmm.control.strategies.dp_speed import solve_speed_dp
from nrmm.cycles import CYCLE_TYPES, generate_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import repeat_cycle, simulate

OUT = Path("results/experiments/economic_repeated")
REPETITIONS, CYCLE_S = 10, 90.0
TRAINING_SEEDS, HELD_OUT_SEEDS = (21, 22), (601, 602)
WEIGHTS = (0.0, 0.03, 0.1, 0.3, 1.0)  # Q_S candidates, g per (% SoC)² and s
MOVE_WEIGHTS = (1e-6, 3e-6, 1e-5, 3e-5)  # R_e candidates, g per (N·m)², at the default Q_S
BASELINES = ("hybrid-rule", "ecms")
SHIPPED_MOVE = MasterMpcParameters().move_weight_g  # the default R_e, always run held-out too
OPTIMUM = "optimum"


def table(label: str):
    """Ten repetitions of the generated cycle ``<type>:<seed>``."""
    kind, _, seed = label.rpartition(":")
    cycle = generate_cycle(kind, CYCLE_S, seed=int(seed))
    return repeat_cycle(cycle, REPETITIONS).drop(columns=["repetition"])


def _row_name(weight: float) -> str:
    return f"economic Q_S {weight:g}"


def _move_row(weight: float) -> str:
    return f"economic R_e {weight:g}"


def run(label: str, row: str) -> dict:
    """One row on one table: totals over the ten repetitions (the optimum: bound and λ)."""
    duty = table(label)
    if row == OPTIMUM:
        solution = solve_speed_dp(duty, ParallelHybridPlant())
        return {"fuel_g": solution.fuel_g, "soc_value_g": solution.soc_value_g}
    if row in BASELINES:
        strategy = make_strategy(row)
    else:
        field = "move_weight_g" if row.startswith("economic R_e") else "soc_weight_g"
        strategy = make_strategy("hybrid-mpc", **{field: float(row.rsplit(" ", 1)[1])})
    s = simulate(duty, strategy, ParallelHybridPlant(), keep_table=False).summary
    return {
        "fuel_g": s["fuel_g"], "delta_soc": s["total_delta_soc"], "stalled": bool(s["stalled"]),
        "below_min_s": s["time_speed_below_min_s"],
        "master_cpu_ms_p99": s.get("master_cpu_ms_p99", float("nan")),
    }  # fmt: skip


def _job(label: str, row: str, force: bool) -> dict:
    config = {"table": label, "row": row, "repetitions": REPETITIONS, "cycle_s": CYCLE_S}
    key = "".join(c if c.isalnum() else "_" for c in f"{label}_{row}")
    return cached_json(OUT, key, force, lambda: run(label, row), config)


def compute(jobs: list[tuple[str, str]], workers: int, force: bool) -> dict:
    out: dict[str, dict] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {job: pool.submit(_job, *job, force) for job in jobs}
        for i, ((label, row), future) in enumerate(futures.items(), 1):
            out.setdefault(label, {})[row] = future.result()
            print(f"[{i}/{len(jobs)}] {label}: {row}", flush=True)
    return out


def corrected(results: dict) -> dict:
    """Per table and row: the SoC-corrected fuel per repetition (the optimum: its bound)."""
    out = {}
    for label, rows in results.items():
        lam = rows[OPTIMUM]["soc_value_g"]
        out[label] = {
            row: (r["fuel_g"] - lam * r.get("delta_soc", 0.0)) / REPETITIONS
            for row, r in rows.items()
        }
    return out


def choose(fuel: dict, weights=WEIGHTS, name=_row_name) -> float:
    """The training weight with the smallest summed corrected fuel."""
    return min(weights, key=lambda w: sum(f[name(w)] for f in fuel.values()))


def fuel_table(results: dict, fuel: dict) -> str:
    labels = list(fuel)
    rows_order = [r for r in next(iter(results.values())) if r != OPTIMUM] + [OPTIMUM]
    body = []
    for row in rows_order:
        values = [fuel[lab][row] for lab in labels]
        soc = [100 * results[lab][row].get("delta_soc", 0.0) for lab in labels]
        cells = [f"{v:.1f} ({d:+.1f})" if row != OPTIMUM else f"{v:.1f}"
                 for v, d in zip(values, soc, strict=True)]  # fmt: skip
        body.append([row, *cells, f"{sum(values):.1f}"])
    return markdown_table(["row", *labels, "sum"], body)


def versus(fuel: dict, row: str) -> str:
    parts = []
    for label, f in fuel.items():
        parts.append(f"{label}: " + ", ".join(f"{100 * (f[row] / f[b] - 1):+.2f} % vs {b}"
                                               for b in BASELINES))  # fmt: skip
    return f"- `{row}`: " + "; ".join(parts)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    training = [f"{t}:{s}" for t in CYCLE_TYPES for s in TRAINING_SEEDS]
    moves = [_move_row(w) for w in MOVE_WEIGHTS]
    rows = [OPTIMUM, *BASELINES, *(_row_name(w) for w in WEIGHTS), *moves]
    train = compute([(lab, row) for lab in training for row in rows], args.workers, args.force)
    train_fuel = corrected(train)
    chosen = choose(train_fuel)
    chosen_move = choose(train_fuel, MOVE_WEIGHTS, _move_row)
    held_labels = [f"{t}:{s}" for t in CYCLE_TYPES for s in HELD_OUT_SEEDS]
    held_moves = dict.fromkeys(_move_row(w) for w in (MOVE_WEIGHTS[0], chosen_move, SHIPPED_MOVE))
    held_rows = [OPTIMUM, *BASELINES, _row_name(0.0), *([_row_name(chosen)] * (chosen != 0.0)),
                 *held_moves]  # fmt: skip
    held = compute([(lab, row) for lab in held_labels for row in held_rows], args.workers,
                   args.force)  # fmt: skip
    held_fuel = corrected(held)
    body = "\n\n".join([
        f"SoC-corrected fuel per repetition [g] (in brackets ΔSoC over the ten repetitions, "
        f"%-points), {REPETITIONS} repetitions of each generated {CYCLE_S:.0f} s cycle; λ of the "
        "correction and the *optimum* row: the speed-aware offline optimum on that table (its "
        "model fuel, a lower bound). Economic master with cycle detection.",
        "## Training tables (seeds 21, 22): the choice",
        fuel_table(train, train_fuel),
        f"**Chosen: Q_S = {chosen:g}** g per (% SoC)² and s (the smallest sum over the Q_S "
        "rows, at the default R_e).",
        versus(train_fuel, _row_name(chosen)),
        f"**Chosen: R_e = {chosen_move:g}** g per (N·m)² (the smallest sum over the R_e rows, "
        "at the default Q_S).",
        versus(train_fuel, _move_row(chosen_move)),
        "## Held-out tables (seeds 601, 602; never used for the choice)",
        fuel_table(held, held_fuel),
        *(versus(held_fuel, _row_name(w)) for w in sorted({0.0, chosen})),
        *(versus(held_fuel, _move_row(w))
          for w in sorted({MOVE_WEIGHTS[0], chosen_move, SHIPPED_MOVE})),
    ])  # fmt: skip
    page = write_results_page(
        "economic-repeated", "The economic master over ten repetitions: its SoC and move weights",
        body,
        "python experiments/exp_economic_repeated.py", computed_at=commits_of([train, held]),
    )  # fmt: skip
    print(body)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
