"""Experiment: the economic master cost against the tracking master, the rule and ECMS.

Stages (each run cached under ``results/experiments/economic/``, keyed by its settings and the
code; rerun with ``--force``):

1. **tuning** on generated *training* cycles (``generate_cycle``, 90 s, types v, y and
   load-carry, seeds 21 and 22, one repetition): the economic master (cycle detection) at its
   defaults (λ = 1175 g per unit SoC, Q_T = 5 g per (% SoC)², operating-line tolerance 0.5 %;
   Q_S = 0.03, chosen over ten repetitions in ``exp_economic_repeated.py``) and with one setting
   changed at a time (λ 900 / 1400, Q_T 0.5 / 50, tolerance 0 / 2 %);
   ``hybrid-rule``, ECMS and the tracking master for reference. The defaults of the package are
   the ones this table supports; the reference and held-out cycles below never enter a choice.
2. **reference**: the four reference cycles, ``--repeat`` repetitions back to back (default 3).
3. **held-out**: generated cycles of each type, seeds 601 and 602 (90 s, one repetition), never
   used for tuning.

Strategies in 2 and 3: conventional, ``hybrid-rule``, ECMS, ``hybrid-mpc`` tracking (eq. 4.50,
Q_m of Table 5.1) and ``hybrid-mpc`` economic, both masters on the online cycle detection; and
two controls that give ``hybrid-rule`` and ECMS the economic master's tighter operating line
(0.5 % instead of 2 % fuel tolerance), so that the share of the difference that comes from the
speed alone shows.

Figures per run: fuel per cycle, SoC-corrected fuel ``fuel − λ ΔSoC`` per cycle with λ = 1175 g
per unit SoC (the DP's marginal value of charge, as ``exp_engine.py``), ΔSoC per cycle, mean
speed, EEC share, stall and time below the driver's minimum speed, master step p50/p99 (wall
time). Results page: ``docs/results/economic.md``.

Run: ``python experiments/exp_economic.py [--repeat 3] [--force]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.strategies.ecms import EcmsStrategy
from nrmm.cycles import CYCLE_TYPES, generate_cycle, reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.simulation import simulate

OUT = Path("results/experiments/economic")
SOC_VALUE_G = 1175.0  # g fuel per unit SoC: the DP's marginal value of charge λ
GENERATED_S = 90.0
TRAINING_SEEDS = (21, 22)
HELD_OUT_SEEDS = (601, 602)
TIGHT_LINE = 0.005  # the economic master's operating-line fuel tolerance
STRATEGIES = (
    "conventional", "hybrid-rule", "ecms", "hybrid-mpc tracking", "hybrid-mpc economic",
    "hybrid-rule line 0.5 %", "ecms line 0.5 %",
)  # fmt: skip
BASELINES = ("hybrid-rule", "ecms")
TUNING = {
    "defaults": {},
    "λ 900": {"charge_value_g": 900.0},
    "λ 1400": {"charge_value_g": 1400.0},
    "Q_T 0.5": {"terminal_weight_g": 0.5},
    "Q_T 50": {"terminal_weight_g": 50.0},
    "line 0 %": {"ool_fuel_tolerance": 0.0},
    "line 2 %": {"ool_fuel_tolerance": 0.02},
}


class TightLineEcms(EcmsStrategy):
    """ECMS with the economic master's operating line (fuel tolerance 0.5 %): a control."""

    def _start(self, plant: Any, first: Any) -> float:
        w0 = super()._start(plant, first)
        s = plant.config.shaft
        self.line_ = OperatingLine.from_engine(
            plant.engine, s.speed_min_rad_s, s.speed_max_rad_s, TIGHT_LINE
        )
        return w0


def _strategy(name: str, master: dict[str, Any] | None = None) -> Any:
    if name == "hybrid-rule line 0.5 %":
        return make_strategy("hybrid-rule", ool_fuel_tolerance=TIGHT_LINE)
    if name == "ecms line 0.5 %":
        return TightLineEcms()
    if name.startswith("hybrid-mpc"):
        cost = name.split()[1]
        return make_strategy(
            "hybrid-mpc", forecaster="cycle-detection", cost=cost, **(master or {})
        )
    return make_strategy(name)


def _cycle(label: str) -> Any:
    kind, _, seed = label.rpartition(":")
    if kind == "reference":
        return reference_cycle(int(seed))
    return generate_cycle(kind, GENERATED_S, seed=int(seed))


def run(label: str, name: str, n_repeats: int, master: dict[str, Any] | None = None) -> dict:
    """One strategy on one cycle (``reference:N`` or ``<type>:<seed>``), per-cycle figures."""
    hybrid = ParallelHybridPlant()
    plant = ConventionalPlant(engine=hybrid.engine) if name == "conventional" else hybrid
    result = simulate(_cycle(label), _strategy(name, master), plant, n_repeats)
    s = result.summary
    delta = s["total_delta_soc"] / n_repeats if plant.has_battery else 0.0
    out = {
        "fuel_g": s["fuel_g"],
        "delta_soc_per_cycle": delta,
        "fuel_corrected_g": s["fuel_g"] - SOC_VALUE_G * delta,
        "mean_speed_rpm": s["mean_speed_rpm"],
        "eec_share": s["eec_share"],
        "stalled": bool(s["stalled"]),
        "below_min_s": s["time_speed_below_min_s"],
        "n_repeats": n_repeats,
    }
    for key in ("master_step_ms_p50", "master_step_ms_p99", "master_fallback_count"):
        if key in s:
            out[key] = s[key]
    return out


def _cached(stage: str, label: str, name: str, repeat: int, force: bool, master=None) -> dict:
    config = {"stage": stage, "cycle": label, "strategy": name, "n_repeats": repeat}
    if master:
        config["master"] = master
    key = f"{stage}_{label}_{name}_{'_'.join(f'{k}{v:g}' for k, v in (master or {}).items())}"
    key = "".join(c if c.isalnum() else "_" for c in key)
    print(f"{stage}: {label} {name} {master or ''}", flush=True)
    return cached_json(OUT, key, force, lambda: run(label, name, repeat, master), config)


def tuning_stage(force: bool) -> dict:
    labels = [f"{t}:{s}" for t in CYCLE_TYPES for s in TRAINING_SEEDS]
    rows: dict[str, dict[str, dict]] = {}
    for name in ("hybrid-rule", "ecms", "hybrid-mpc tracking"):
        rows[name] = {lab: _cached("tuning", lab, name, 1, force) for lab in labels}
    for setting, master in TUNING.items():
        rows[f"economic {setting}"] = {
            lab: _cached("tuning", lab, "hybrid-mpc economic", 1, force, master) for lab in labels
        }
    return rows


def evaluation_stage(stage: str, labels: list[str], repeat: int, force: bool) -> dict:
    return {lab: {n: _cached(stage, lab, n, repeat, force) for n in STRATEGIES} for lab in labels}


def _f(x: float, digits: int = 1) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def tuning_markdown(rows: dict) -> str:
    labels = list(next(iter(rows.values())))
    header = ["setting", *labels, "sum [g]"]
    body = []
    for name, per in rows.items():
        values = [per[lab]["fuel_corrected_g"] for lab in labels]
        body.append([name, *(_f(v) for v in values), _f(sum(values))])
    return markdown_table(header, body)


def evaluation_markdown(results: dict) -> str:
    header = [
        "cycle", "strategy", "fuel [g]", "fuel SoC-corr. [g]", "ΔSoC/cycle %", "mean rpm", "EEC",
        "stall", "below ω_min [s]", "master p50/p99 ms",
    ]  # fmt: skip
    body = []
    for label, per in results.items():
        for name, r in per.items():
            master = (
                f"{r['master_step_ms_p50']:.1f} / {r['master_step_ms_p99']:.1f}"
                if "master_step_ms_p50" in r
                else "–"
            )
            body.append([
                label, name, _f(r["fuel_g"]), _f(r["fuel_corrected_g"]),
                f"{100 * r['delta_soc_per_cycle']:+.3f}", f"{r['mean_speed_rpm']:.0f}",
                f"{r['eec_share']:.2f}", "yes" if r["stalled"] else "no", _f(r["below_min_s"], 2),
                master,
            ])  # fmt: skip
    return markdown_table(header, body)


def verdict(results: dict) -> str:
    """Per cycle: does the economic master beat each baseline on SoC-corrected fuel?"""
    lines = []
    for label, per in results.items():
        econ = per["hybrid-mpc economic"]["fuel_corrected_g"]
        parts = []
        for base in (*BASELINES, "hybrid-mpc tracking"):
            diff = 100.0 * (econ / per[base]["fuel_corrected_g"] - 1.0)
            parts.append(f"{base} {diff:+.1f} %")
        lines.append(f"- {label}: economic vs " + ", ".join(parts))
    wins = sum(
        all(per["hybrid-mpc economic"]["fuel_corrected_g"] < per[b]["fuel_corrected_g"]
            for b in BASELINES)
        for per in results.values()
    )  # fmt: skip
    lines.append(f"- better than both `hybrid-rule` and ECMS on {wins} of {len(results)} cycles")
    return "\n".join(lines)


def markdown(tuning: dict, reference: dict, held_out: dict, repeat: int) -> str:
    return "\n".join([
        "SoC-corrected fuel: fuel − λ ΔSoC per cycle, λ = 1175 g per unit SoC. Both masters on",
        "the online cycle detection. *line 0.5 %*: the strategy with the economic master's",
        "operating line (a control for the speed's share of the difference).",
        "",
        "## Tuning on generated training cycles (seeds 21, 22)",
        "",
        "SoC-corrected fuel [g] per cycle; the economic master with one setting changed at a",
        "time from its defaults.",
        "",
        tuning_markdown(tuning),
        "",
        f"## Reference cycles ({repeat} repetitions)",
        "",
        evaluation_markdown(reference),
        "",
        verdict(reference),
        "",
        "## Held-out generated cycles (seeds 601, 602; never used for tuning)",
        "",
        evaluation_markdown(held_out),
        "",
        verdict(held_out),
        "",
    ])  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    tuning = tuning_stage(args.force)
    reference = evaluation_stage(
        "reference", [f"reference:{n}" for n in (1, 2, 3, 4)], args.repeat, args.force
    )
    held_out = evaluation_stage(
        "held-out", [f"{t}:{s}" for t in CYCLE_TYPES for s in HELD_OUT_SEEDS], 1, args.force
    )
    text = markdown(tuning, reference, held_out, args.repeat)
    cmd = "python experiments/exp_economic.py"
    slug = "economic"
    if args.repeat != 3:
        cmd += f" --repeat {args.repeat}"
        slug += f"-x{args.repeat}"
    page = write_results_page(
        slug,
        "Economic master cost: against the tracking master, the rule and ECMS",
        text,
        cmd,
        computed_at=commits_of({"t": tuning, "r": reference, "h": held_out}),
    )
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
