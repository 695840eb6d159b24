"""Experiment: optimal DoE (issue 4, section 3.4.1): Γ1 on the step profile vs Γ2 on the optimal
excitation, both validated on the SoC validation signal, on the virtual cell at 22.5 °C.

Shortened signals (lab time is costly here: ~2-4 min of wall time per hour at 100 Hz), all in
the SoC window 0.48..0.72:

* a priori data: 300 s of the lab's random excitation (seed 1) -> the *linear* reference LMN
  (one local model, Table 3.1 inputs, partition on SoC only: M = 1);
* Γ1 training: the step profile walking 0.72 -> 0.48 -> 0.72 (rates 1/2/3C, holds 10-40 s);
* Γ2 training: the extended optimal excitation (4 SoC levels × 120 s of D-optimal current,
  bounds from the histogram of the lab's load cycle and the limitation ratio, each sequence
  charge-neutral, pulses with 8× rests between the levels);
* validation: the SoC validation signal 0.7 -> 0.5 -> 0.65 (load cycles ± 1C).

Both models: Table 3.1 structure (Z = [SoC, hyst], Q = [current], orders 5/5, M = 30).
Reported: mean absolute error (dissertation: 56.25 mV Γ1, 5.44 mV Γ2), MSE, NRMSE, the
D-criterion (log det FIM under the linear reference and under each fitted model) of both
training signals and the parameter variance reduction.

Run: ``python experiments/exp_doe.py [--stage lab|all|plots] [--force]``; writes
``results/experiments/doe/*.json``, ``doe.md`` and the plots ``doe_fig37.png``, ``doe_fig39.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores

import numpy as np
from _cache import cached_json

from nrmm.battery.cell import LmnCellModel
from nrmm.battery.features import SOC_COLUMN
from nrmm.battery.structures import GAMMA1, GAMMA2, PartitionTerm

OUT = Path("results/experiments/doe")
TEMP = 22.5
SOC_WINDOW = (0.48, 0.72)
STEP_KW = dict(
    soc_high=0.72, soc_low=0.48, crates=(1.0, 2.0, 3.0), hold_s=(10.0, 40.0), rest_s=20.0
)
VALID_KW = dict(soc_targets=(0.7, 0.5, 0.65))
APRIORI_KW = dict(soc_range=(0.45, 0.75), initial_soc=0.6)
DESIGN_KW = dict(
    n_levels=4,
    sequence_s=120.0,
    n_intervals=6,
    pulse_crate=5.0,
    min_pulse_s=10.0,
    charge_neutral=True,  # each sequence stays at its SoC level (the bounds are asymmetric)
)
LINEAR = GAMMA1.with_changes(
    name="linear-reference",
    partitions=(PartitionTerm(SOC_COLUMN, 0.75),),
    n_local_models=1,
    description="one local model (linear ARX 5/5) as the DoE reference (section 2.3.1)",
)


def _cached(name: str, force: bool, compute) -> dict[str, Any]:
    return cached_json(OUT, name, force, compute)


def measure_fixed() -> dict[str, Any]:
    """The lab runs that do not depend on the design (cached by the lab)."""
    from nrmm.lab import run_signal

    return {
        "apriori": run_signal("random", TEMP, seed=1, duration_s=300.0, signal_kwargs=APRIORI_KW),
        "step": run_signal("step", TEMP, seed=0, signal_kwargs=STEP_KW),
        "validation": run_signal("soc-validation", TEMP, seed=0, signal_kwargs=VALID_KW),
    }


def reference_model(apriori) -> LmnCellModel:
    return LmnCellModel(LINEAR).fit(apriori)


def design(reference: LmnCellModel):
    from nrmm.battery.doe_constraints import design_excitation
    from nrmm.lab import limitation_ratio, load_cycle

    cycle = load_cycle(reference.capacity_Ah_, reference.dt_s_)
    return design_excitation(
        reference,
        cycle.current_A,
        SOC_WINDOW,
        limitation_ratio,
        temperature_degC=TEMP,
        seed=0,
        **DESIGN_KW,
    )


def measure_design(excitation):
    from nrmm.lab import Signal, run_signal

    signal = Signal(
        "optimal-doe",
        excitation.dt_s,
        excitation.current_A,
        excitation.initial_soc,
        params={"design": DESIGN_KW, "soc_window": list(SOC_WINDOW)},
    )
    return run_signal("file", TEMP, seed=0, signal=signal)


def _errors(model: LmnCellModel, table) -> dict[str, float]:
    from nrmm.signals import error_metrics

    warm = model.warmup_samples
    y_hat = model.simulate(table)
    out = error_metrics(table["voltage_V"].to_numpy(float)[warm:], y_hat[warm:])
    return {k: float(v) for k, v in out.items()}


def _d_criteria(model: LmnCellModel, table) -> dict[str, float]:
    from nrmm.battery.doe_constraints import signal_log_det

    soc0 = float(table["soc"].iloc[0])
    return signal_log_det(model, table["current_A"].to_numpy(float), soc0, TEMP)


def stage_all(force: bool) -> dict[str, Any]:
    from nrmm.battery.model_io import save_model

    tables = measure_fixed()
    ref = reference_model(tables["apriori"])
    OUT.mkdir(parents=True, exist_ok=True)
    save_model(ref, OUT / "reference.json")
    t0 = time.perf_counter()
    excitation = design(ref)
    design_s = time.perf_counter() - t0
    excitation.to_frame().to_parquet(OUT / "excitation.parquet")
    optimal = measure_design(excitation)
    gamma1 = LmnCellModel(GAMMA1).fit(tables["step"])
    gamma2 = LmnCellModel(GAMMA2).fit(optimal)
    save_model(gamma1, OUT / "gamma1.json")
    save_model(gamma2, OUT / "gamma2.json")
    result: dict[str, Any] = {
        "design_wall_s": design_s,
        "design_levels": excitation.levels,
        "signals_s": {
            "apriori": len(tables["apriori"]) * 0.01,
            "step": len(tables["step"]) * 0.01,
            "optimal": len(optimal) * 0.01,
            "validation": len(tables["validation"]) * 0.01,
        },
        "reference_errors_on_validation": _errors(ref, tables["validation"]),
    }
    for name, model, train in (("gamma1", gamma1, tables["step"]), ("gamma2", gamma2, optimal)):
        result[name] = {
            "training": _errors(model, train),
            "validation": _errors(model, tables["validation"]),
        }
    # D-criterion of both training signals (per second, the signals differ in length) under the
    # linear reference; and the parameter variance reduction of the reference's parameters
    d = {}
    for label, table in (("step", tables["step"]), ("optimal", optimal)):
        crit = _d_criteria(ref, table)
        d[label] = {**crit, "n_samples": len(table)}
    p = ref.network_.n_parameters
    # per-sample information: log det(I/N); the variance ratio per parameter (geometric mean)
    for label in d:
        d[label]["log_det_per_sample"] = d[label]["log_det"] - p * np.log(d[label]["n_samples"])
    d["geometric_variance_ratio_optimal_vs_step_same_length"] = float(
        np.exp(-(d["optimal"]["log_det_per_sample"] - d["step"]["log_det_per_sample"]) / p)
    )
    d["geometric_variance_ratio_optimal_vs_step_as_measured"] = float(
        np.exp(-(d["optimal"]["log_det"] - d["step"]["log_det"]) / p)
    )
    result["d_criterion_reference"] = d
    _plots(tables, optimal, excitation, gamma1, gamma2)
    return result


def _plots(tables, optimal, excitation, gamma1, gamma2) -> None:
    from nrmm.reporting.doe_plots import plot_optimal_excitation, plot_validation_zoom

    plot_optimal_excitation(
        optimal, excitation.to_frame(), gamma2.simulate(optimal), OUT.parent / "doe_fig37.png"
    )
    val = tables["validation"]
    plot_validation_zoom(
        val,
        {"Γ1 (step profile)": gamma1.simulate(val), "Γ2 (optimal DoE)": gamma2.simulate(val)},
        OUT.parent / "doe_fig39.png",
    )


def variance_stage() -> dict[str, Any]:
    """Per-parameter variances diag(I⁻¹) of the linear reference's 12 parameters, both signals
    at equal length (the first N samples of the longer one: the optimal excitation's length)."""
    import pandas as pd

    from nrmm.battery.doe import fisher_information, sensitivities
    from nrmm.battery.model_io import load_model

    ref = load_model(OUT / "reference.json")
    tables = measure_fixed()
    design = pd.read_parquet(OUT / "excitation.parquet")
    optimal = measure_design_frame(design)
    n = min(len(optimal), len(tables["step"]))
    out = {}
    for label, table in (("step", tables["step"]), ("optimal", optimal)):
        cut = table.iloc[:n]
        sens = sensitivities(ref, cut["current_A"].to_numpy(float), float(cut["soc"].iloc[0]), TEMP)
        fim = fisher_information(sens.psi, 1e-3 / np.ptp(ref.network_.scalers["voltage_V"]))
        out[label] = np.diag(np.linalg.inv(fim)).tolist()
    ratio = np.asarray(out["optimal"]) / np.asarray(out["step"])
    return {"n_samples": n, "variance": out, "ratio_optimal_over_step": ratio.tolist()}


def measure_design_frame(design):
    from nrmm.lab import Signal, run_signal

    signal = Signal(
        "optimal-doe",
        0.01,
        design["current_A"].to_numpy(float),
        SOC_WINDOW[1],  # design_excitation starts at the top of the SoC range
        params={"design": DESIGN_KW, "soc_window": list(SOC_WINDOW)},
    )
    return run_signal("file", TEMP, seed=0, signal=signal)


def free_run_stage() -> dict[str, Any]:
    """Γ1 and Γ2 again with LOLIMOT's free-run selection (splits judged by the simulated, not
    the one-step-predicted output): does Γ2 stay stable on its own training signal?"""
    import pandas as pd

    tables = measure_fixed()
    optimal = measure_design_frame(pd.read_parquet(OUT / "excitation.parquet"))
    out: dict[str, Any] = {}
    for name, structure, train in (("gamma1", GAMMA1, tables["step"]), ("gamma2", GAMMA2, optimal)):
        model = LmnCellModel(structure, selection="free-run").fit(train)
        out[name] = {
            "training": _errors(model, train),
            "validation": _errors(model, tables["validation"]),
        }
    return out


def write_markdown(result: dict[str, Any]) -> None:
    g1, g2 = result["gamma1"], result["gamma2"]
    d = result["d_criterion_reference"]
    lines = [
        "| model | training signal | training MAE (mV) | validation MAE (mV) | validation NRMSE | "
        "validation max err (mV) |",
        "|---|---|---|---|---|---|",
    ]
    for name, label, r in (("Γ1", "step profile", g1), ("Γ2", "optimal excitation", g2)):
        lines.append(
            f"| {name} | {label} | {1e3 * r['training']['mean_abs']:.2f} | "
            f"{1e3 * r['validation']['mean_abs']:.2f} | {r['validation']['nrmse']:.4f} | "
            f"{1e3 * r['validation']['max_abs']:.1f} |"
        )
    lines += [
        "",
        "| training signal | length (s) | log det I (linear reference) | "
        "per sample: log det(I/N) |",
        "|---|---|---|---|",
    ]
    for label in ("step", "optimal"):
        lines.append(
            f"| {label} | {result['signals_s'][label]:.0f} | {d[label]['log_det']:.1f} | "
            f"{d[label]['log_det_per_sample']:.1f} |"
        )
    lines += [
        "",
        f"Geometric-mean parameter variance, optimal / step: "
        f"{d['geometric_variance_ratio_optimal_vs_step_as_measured']:.3g} as measured, "
        f"{d['geometric_variance_ratio_optimal_vs_step_same_length']:.3g} at equal length.",
    ]
    if "variance" in result:
        v = result["variance"]
        ratio = np.asarray(v["ratio_optimal_over_step"])
        lines += [
            "",
            f"Variance of each reference parameter, optimal / step, first {v['n_samples']} "
            "samples of each signal (a_1..a_5, b_0..b_5, bias):",
            "",
            "| "
            + " | ".join([*(f"a{j}" for j in range(1, 6)), *(f"b{j}" for j in range(6)), "c"])
            + " |",
            "|" + "---|" * ratio.size,
            "| " + " | ".join(f"{r:.3g}" for r in ratio) + " |",
        ]
    (OUT.parent / "doe.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=("lab", "all", "plots", "free-run"), default="all")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    if args.stage == "lab":
        tables = measure_fixed()
        print({k: len(v) for k, v in tables.items()})
        return
    if args.stage == "plots":  # redraw from the saved models and the cached lab runs
        import pandas as pd

        from nrmm.battery.model_io import load_model

        design = pd.read_parquet(OUT / "excitation.parquet")

        class _Design:
            def to_frame(self):
                return design

        gammas = [load_model(OUT / f"gamma{k}.json") for k in (1, 2)]
        _plots(measure_fixed(), measure_design_frame(design), _Design(), *gammas)
        return
    if args.stage == "free-run":
        print(json.dumps(_cached("free_run", args.force, free_run_stage), indent=1))
        return
    result = _cached("doe", args.force, lambda: stage_all(args.force))
    result["variance"] = _cached("variance", args.force, variance_stage)
    write_markdown(result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
