"""Experiment: the contraction of the master's two loops (section 4.3.5, Fig. 4.6/4.7 analogs).

The outer loop is a fixed-point iteration on the ICE power plan (``nrmm.control.mpc.master``):
Theorem 1 (Banach) needs ``‖X_{k+1} − X_k‖ ≤ L ‖X_k − X_{k−1}‖`` with ``L < 1``. The
dissertation shows ``L < 1`` over the set of possible configurations; here ``hybrid-mpc`` runs
in closed loop with an outer budget of ``--iterations`` (default 8, instead of 3) and a
tolerance of 1e-3 W, so each master step shows its iterates until they settle, and every step's
``L`` estimate (the largest ratio of successive step norms,
:func:`nrmm.control.mpc.contraction.lipschitz_estimate`) is collected. The configurations: the
four reference cycles and three generated cycles of 90 s (``v``, ``y``, ``load-carry``, seeds
601-603, used for nothing else), under both master costs (``economic``, the default, and
``tracking``, eq. 4.50), with the cycle-detection forecast.

The inner loop (the voltage relaxation of ``nrmm.control.mpc.master_model.linearize``, Fig. 4.6)
is measured in the same runs, its budget kept at 10 passes and its tolerance lowered to 1e-9 V:
an estimate per outer iteration.

Reported per cost and cycle: master steps, steps with at least two nonzero iterations (the
others settle at once or are fallbacks), the share of those with ``L < 1``, the median, 95th
percentile and largest ``L``, the mean number of iterations to settle below 1 W. Figure: each
pair of successive step norms (``‖X_k − X_{k−1}‖``, ``‖X_{k+1} − X_k‖``), below the diagonal
where the map contracts.

Run: ``python experiments/exp_contraction.py [--iterations 8] [--force]`` (about 2 min).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.mpc.contraction import contraction_ratios, lipschitz_estimate
from nrmm.cycles import generate_cycle, reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

OUT = Path("results/experiments/contraction")
COSTS = ("economic", "tracking")
GENERATED = (("v", 601), ("y", 602), ("load-carry", 603))
GENERATED_S = 90.0
SETTLED_W = 1.0
SETTLED_V = 1e-3
INNER_ITERATIONS = 10  # the shipped budget; its tolerance 0.1 V is lowered to 1e-9 V here


def _cycles() -> dict:
    cycles = {f"reference-{n}": (lambda n=n: reference_cycle(n)) for n in (1, 2, 3, 4)}
    for kind, seed in GENERATED:
        label = f"{kind} (seed {seed})"
        cycles[label] = lambda k=kind, s=seed: generate_cycle(k, GENERATED_S, seed=s)
    return cycles


def run(load_cycle, cost: str, iterations: int) -> dict:
    """One closed-loop run; every master step's outer step norms."""
    cycle = load_cycle()
    strategy = make_strategy(
        "hybrid-mpc", cycle=cycle, forecaster="cycle-detection", cost=cost,
        outer_iterations=iterations, outer_tolerance_W=1e-3,
        inner_iterations=INNER_ITERATIONS, inner_tolerance_V=1e-9,
    )  # fmt: skip
    simulate(cycle, strategy, ParallelHybridPlant())
    statuses = strategy.master_.statuses_
    return {
        "norms": [list(s.outer_step_norms_W) for s in statuses],
        "inner_norms": [list(n) for s in statuses for n in s.inner_step_norms_V],
        "fallbacks": int(sum(s.fallback for s in statuses)),
    }


def summarize(result: dict, key: str = "norms", settled: float = SETTLED_W) -> dict:
    norms = result[key]
    estimates = np.array([lipschitz_estimate(n) for n in norms if len(contraction_ratios(n))])
    settle = [next((k + 1 for k, v in enumerate(n) if v < settled), len(n) + 1) for n in norms if n]
    return {
        "steps": len(norms),
        "estimated": int(estimates.size),
        "share_below_1": float(np.mean(estimates < 1.0)) if estimates.size else float("nan"),
        "median": float(np.median(estimates)) if estimates.size else float("nan"),
        "p95": float(np.percentile(estimates, 95)) if estimates.size else float("nan"),
        "max": float(estimates.max()) if estimates.size else float("nan"),
        "settle_mean": float(np.mean(settle)) if settle else float("nan"),
        "fallbacks": result["fallbacks"],
    }


def _pairs(norm_lists) -> np.ndarray:
    pairs = [(a, b) for n in norm_lists for a, b in itertools.pairwise(n) if a > 0.0 and b > 0.0]
    return np.array(pairs).reshape(-1, 2)


def plot(results: dict, path: Path) -> None:
    panels = [
        (f"outer loop, {cost} cost", "W", [n for r in results[cost].values() for n in r["norms"]])
        for cost in COSTS
    ]
    inner = [n for cost in COSTS for r in results[cost].values() for n in r["inner_norms"]]
    panels.append(("inner loop (voltage), both costs", "V", inner))
    fig, axes = plt.subplots(1, len(panels), figsize=(14, 4.4))
    for ax, (title, unit, norm_lists) in zip(axes, panels, strict=True):
        pairs = _pairs(norm_lists)
        ax.loglog(pairs[:, 0], pairs[:, 1], ".", ms=2, alpha=0.4)
        if pairs.size:
            lo, hi = float(pairs.min()), float(pairs.max())
            ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="L = 1")
        ax.set_title(title)
        ax.set_xlabel(f"‖X_k − X_{{k−1}}‖₂ [{unit}]")
        ax.set_ylabel(f"‖X_{{k+1}} − X_k‖₂ [{unit}]")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(loc="upper left")
    fig.suptitle("Master MPC: successive steps of the fixed-point iterations (Fig. 4.6/4.7 analog)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _f(x: float, digits: int = 2) -> str:
    return "—" if not np.isfinite(x) else f"{x:.{digits}f}"


def _table(results: dict, key: str, settled: float, unit: str) -> str:
    rows = []
    for cost in COSTS:
        for label, result in results[cost].items():
            s = summarize(result, key, settled)
            rows.append([
                cost, label, s["steps"], s["estimated"], _f(100 * s["share_below_1"], 1),
                _f(s["median"]), _f(s["p95"]), _f(s["max"]), _f(s["settle_mean"], 1),
                s["fallbacks"],
            ])  # fmt: skip
    return markdown_table(
        ["cost", "cycle", "iterations" if key == "inner_norms" else "master steps",
         "with an L estimate", "L < 1 [%]", "median L", "p95 L", "max L",
         f"iterations to < {settled:g} {unit}", "fallbacks"],
        rows,
    )  # fmt: skip


def markdown(results: dict, iterations: int) -> str:
    return "\n\n".join([
        f"`hybrid-mpc` with the cycle-detection forecast, the outer budget raised from 3 to "
        f"{iterations} iterations and its tolerance to 1e-3 W, the inner (voltage relaxation) "
        f"budget {INNER_ITERATIONS} passes with its tolerance lowered from 0.1 V to 1e-9 V. *L*: "
        "the largest ratio of successive step norms (eq. 4.74), per master step for the outer "
        "loop (the ICE power plan), per outer iteration for the inner loop (the voltage "
        "trajectory). A sequence has an estimate when it took at least two nonzero steps.",
        "### Outer loop (Fig. 4.7)",
        _table(results, "norms", SETTLED_W, "W"),
        "### Inner loop (Fig. 4.6)",
        _table(results, "inner_norms", SETTLED_V, "V"),
        "![Successive steps of both loops](img/contraction.png)",
    ])  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    results: dict = {cost: {} for cost in COSTS}
    for cost in COSTS:
        for label, load in _cycles().items():
            print(f"{cost}: {label}", flush=True)
            config = {"cycle": label, "cost": cost, "iterations": args.iterations,
                      "inner_iterations": INNER_ITERATIONS, "inner_tolerance_V": 1e-9}  # fmt: skip
            name = "".join(c if c.isalnum() else "_" for c in f"{cost}_{label}")
            results[cost][label] = cached_json(
                OUT, name, args.force, lambda ld=load, c=cost: run(ld, c, args.iterations), config
            )
    OUT.mkdir(parents=True, exist_ok=True)
    plot(results, OUT / "contraction.png")
    body = markdown(results, args.iterations)
    command = "python experiments/exp_contraction.py" + (
        f" --iterations {args.iterations}" if args.iterations != 8 else ""
    )
    write_results_page("contraction", "Contraction of the master's outer loop", body, command,
                       [OUT / "contraction.png"], commits_of(results))  # fmt: skip
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
