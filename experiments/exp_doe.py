"""Experiment: optimal DoE (section 3.4.1): Γ1 on the step profile vs Γ2 on the optimal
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
The control (``--stage random-control``, part of ``all``): Γ2 trained on the equal-budget
random controls of the same design (seeds 0..2: the same pulses, rests and sample-wise bounds,
uniform draws within them held 2 s, each sequence charge-neutral), so that the optimisation is
the only difference.
Reported: mean absolute error (dissertation: 56.25 mV Γ1, 5.44 mV Γ2), MSE, NRMSE, the
D-criterion (log det FIM under the linear reference and under each fitted model) of both
training signals and the parameter variance reduction.

Second part (``--stage retrain``): Γ3..Γ5 and gamma5-lowpass of exp_lmn's Table 3.3 analog
retrained on a second, full-range design (SoC 0.1..0.9, 7 levels) measured at exp_lmn's ten
temperatures, against exp_lmn's random-excitation models and an equal-budget random baseline.

Run: ``python experiments/exp_doe.py [--stage all|first|lab|plots|free-run|random-control|
retrain-lab|retrain] [--force]`` (``all``, the default, runs both parts, ``first`` the first;
``retrain-lab --parts optimal`` and ``--parts random,validation`` fill the lab cache from two
processes); writes ``results/experiments/doe/*.json`` (keyed by settings and code version), the
results pages ``docs/results/doe.md`` and ``docs/results/doe-retrain.md`` and the plots
``doe_fig37.png``, ``doe_fig39.png``, ``doe_fig34.png``, ``doe_retrain_gamma5.png``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores

import numpy as np
from _cache import cached_json, commits_of
from _lmn_lab import LAB_TEMPS, STRUCTURES
from _results import write_results_page

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import SOC_COLUMN
from nrmm.battery.models.io import save_model
from nrmm.battery.models.structures import GAMMA1, GAMMA2, PartitionTerm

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
CONTROL_SEEDS = (0, 1, 2)  # the random controls of the optimal design
LINEAR = GAMMA1.with_changes(
    name="linear-reference",
    partitions=(PartitionTerm(SOC_COLUMN, 0.75),),
    n_local_models=1,
    description="one local model (linear ARX 5/5) as the DoE reference (section 2.3.1)",
)


SETTINGS = {
    "temperature_degC": TEMP,
    "soc_window": SOC_WINDOW,
    "step": STEP_KW,
    "validation": VALID_KW,
    "a_priori": APRIORI_KW,
    "design": DESIGN_KW,
}
# The exp_lmn results the retrain stage reads: their contents are part of its cache key.
LMN_INPUTS = ("lab_tau.json", "lab_table33.json", "lab_gamma3.json", "lab_gamma4.json",
              "lab_gamma5.json", "lab_gamma5-lowpass.json")  # fmt: skip


def _lmn_inputs() -> dict[str, str | None]:
    import exp_lmn

    paths = [exp_lmn.OUT / name for name in LMN_INPUTS]
    return {
        str(p): hashlib.sha256(p.read_bytes()).hexdigest()[:16] if p.exists() else None
        for p in paths
    }


def _cached(name: str, force: bool, compute) -> dict[str, Any]:
    config: dict[str, Any] = {"stage": name, "settings": SETTINGS}
    if name.startswith("retrain"):
        config["lmn_inputs"] = _lmn_inputs()
    return cached_json(OUT, name, force, compute, config)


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
    from nrmm.battery.doe.constraints import design_excitation
    from nrmm.lab import load_cycle
    from nrmm.lab.excitation import limitation_ratio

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


def measure_design(excitation, name: str = "optimal-doe"):
    from nrmm.lab import Signal, run_signal

    signal = Signal(
        name,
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
    from nrmm.battery.doe.constraints import signal_log_det

    soc0 = float(table["soc"].iloc[0])
    return signal_log_det(model, table["current_A"].to_numpy(float), soc0, TEMP)


def stage_all(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.io import save_model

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


def random_control_stage() -> dict[str, Any]:
    """Γ2 trained on the equal-budget random controls of the optimal design (the same pulses,
    rests and sample-wise bounds; :func:`nrmm.battery.doe.random_control.random_control`), one
    per seed of :data:`CONTROL_SEEDS`, validated on the SoC validation signal like Γ2."""
    from nrmm.battery.doe.random_control import random_control

    tables = measure_fixed()
    ref = reference_model(tables["apriori"])
    excitation = design(ref)
    controls = []
    for seed in CONTROL_SEEDS:
        measured = measure_design(random_control(excitation, seed=seed), f"random-control-{seed}")
        gamma2 = LmnCellModel(GAMMA2).fit(measured)
        controls.append({
            "seed": seed, "n_samples": len(measured),
            "training": _errors(gamma2, measured),
            "validation": _errors(gamma2, tables["validation"]),
            "log_det_reference": _d_criteria(ref, measured)["log_det"],
        })  # fmt: skip
        print(f"random control {seed}: validation MAE {_mae_mV(controls[-1]['validation'])} mV")
    return {"controls": controls}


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

    from nrmm.battery.doe.fisher import fisher_information, sensitivities
    from nrmm.battery.models.io import load_model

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


# -- retrain the Table 3.3 analog (exp_lmn --stage lab) on the optimal excitation ------------
# A second design for the whole SoC range of the validation signals (0.15..0.85), measured at
# exp_lmn's ten LAB_TEMPS (12.5..35 °C, as section 3.4.2 did); the 22.5 °C Γ1/Γ2 design above
# covers 0.48..0.72 only. Same linear reference (reference.json), 10C pulses with 8x rests.
RETRAIN_SOC = (0.1, 0.9)
RETRAIN_DESIGN_KW = dict(
    n_levels=7,
    sequence_s=120.0,
    n_intervals=6,
    pulse_crate=10.0,
    min_pulse_s=10.0,
    charge_neutral=True,
)
RETRAIN_MODELS = ("gamma3", "gamma4", "gamma5", "gamma5-lowpass")
RETRAIN_CHECKS = {
    "temperature validation": ("temperature-validation", 25.0),
    **{f"SoC validation {t:g} °C": ("soc-validation", t) for t in (25.0, 20.0, 30.0)},
}


def retrain_design() -> Any:
    """The full-range design (cached ``excitation_full.parquet`` + ``design_full.json``)."""
    import pandas as pd

    from nrmm.battery.doe.constraints import design_excitation
    from nrmm.battery.models.io import load_model
    from nrmm.lab import load_cycle
    from nrmm.lab.excitation import limitation_ratio

    path = OUT / "excitation_full.parquet"
    if not path.exists():
        ref = load_model(OUT / "reference.json")
        cycle = load_cycle(ref.capacity_Ah_, ref.dt_s_)
        t0 = time.perf_counter()
        excitation = design_excitation(
            ref,
            cycle.current_A,
            RETRAIN_SOC,
            limitation_ratio,
            temperature_degC=TEMP,
            seed=0,
            **RETRAIN_DESIGN_KW,
        )
        info = {"design_wall_s": time.perf_counter() - t0, "levels": excitation.levels}
        (OUT / "design_full.json").write_text(json.dumps(info, indent=1))
        excitation.to_frame().to_parquet(path)
        print(f"  full-range design: {info['design_wall_s']:.0f} s", flush=True)
    return pd.read_parquet(path)


def _optimal_signal(design) -> Any:
    from nrmm.lab import Signal

    return Signal(
        "optimal-doe-full",
        0.01,
        design["current_A"].to_numpy(float),
        RETRAIN_SOC[1],  # design_excitation starts at the top of its SoC range
        params={"design": RETRAIN_DESIGN_KW, "soc_window": list(RETRAIN_SOC)},
    )


def retrain_lab(parts: tuple[str, ...], only_temps: tuple[float, ...] = ()) -> dict[str, list]:
    """The lab runs of the retrain stage (cached by the lab; run ``parts`` in two processes to
    use both cores): ``optimal`` (the design at each LAB_TEMPS), ``random`` (equal-budget
    random excitation: exp_lmn's signal and seeds, as long as the optimal one) and
    ``validation`` (exp_lmn's validation runs, same arguments); ``only_temps`` restricts the
    first two to some of LAB_TEMPS (to split them between processes)."""

    from nrmm.lab import run_signal

    design = retrain_design()
    signal = _optimal_signal(design)
    duration_s = len(design) * 0.01
    out: dict[str, list] = {}
    for part in parts:
        if part == "validation":
            out[part] = [run_signal(n, t, seed=0) for n, t in RETRAIN_CHECKS.values()]
            continue
        for k, t in enumerate(LAB_TEMPS):
            if only_temps and t not in only_temps:
                continue
            t0 = time.perf_counter()
            if part == "optimal":
                table = run_signal("file", t, seed=100 + k, signal=signal)
            else:
                table = run_signal("random", t, seed=100 + k, duration_s=duration_s)
            print(f"  {part} @ {t:g} °C: {time.perf_counter() - t0:.0f} s", flush=True)
            out.setdefault(part, []).append(table)
    return out


def retrain_fit(label: str, name: str, train: list, force: bool = False) -> float:
    """Fit ``name`` (of RETRAIN_MODELS) on ``train`` with exp_lmn's lab settings (dt 0.01 s, τ
    from its cached lab_tau) into ``retrain_full_<label>_<name>.json``, its CPU seconds beside it in
    ``.fit.json``; resumable (an existing model is kept unless ``force``). Returns the CPU s."""
    import exp_lmn

    path = OUT / f"retrain_full_{label}_{name}.json"
    record = path.with_suffix(".fit.json")
    if path.exists() and record.exists() and not force:
        return float(json.loads(record.read_text())["fit_cpu_s"])
    structure = STRUCTURES[name]
    tau_s = json.loads((exp_lmn.OUT / "lab_tau.json").read_text())["time_constant_s"]
    t0 = time.process_time()
    model = LmnCellModel(structure, dt_s=0.01, relaxation_time_constant_s=tau_s).fit(train)
    cpu_s = time.process_time() - t0
    save_model(model, path)
    record.write_text(json.dumps({"fit_cpu_s": cpu_s, "n_samples": sum(map(len, train))}))
    print(f"  {label}/{name}: fitted in {cpu_s:.0f} s CPU", flush=True)
    return cpu_s


def retrain_stage(force: bool, with_random: bool) -> dict[str, Any]:
    """RETRAIN_MODELS trained on the optimal excitation at the ten temperatures (and, if
    ``with_random``, on equal-budget random excitation), validated on exp_lmn's validation runs
    (same run_signal arguments), beside exp_lmn's own random-excitation models."""
    import exp_lmn

    from nrmm.battery.models.io import load_model

    runs = retrain_lab(("optimal", *(("random",) if with_random else ()), "validation"))
    sets = {"optimal": runs["optimal"], **({"random-equal": runs["random"]} if with_random else {})}
    fit_s = {
        f"{label}/{name}": retrain_fit(label, name, train, force)
        for label, train in sets.items()
        for name in RETRAIN_MODELS
    }
    tau_s = json.loads((exp_lmn.OUT / "lab_tau.json").read_text())["time_constant_s"]
    tables = dict(zip(RETRAIN_CHECKS, runs["validation"], strict=True))
    lo = min(float(t["soc"].min()) for t in sets["optimal"])
    hi = max(float(t["soc"].max()) for t in sets["optimal"])
    out: dict[str, Any] = {}
    inside: dict[str, Any] = {}
    stability: dict[str, Any] = {}
    for label in ["random-table33", *sets]:
        for name in RETRAIN_MODELS:
            if label == "random-table33":  # exp_lmn's models, recomputed for the SoC mask
                model = load_model(exp_lmn.OUT / f"lab_{name}.json")
            else:
                model = load_model(OUT / f"retrain_full_{label}_{name}.json")
            stability.setdefault(label, {})[name] = _stability(model)
            for sig, tab in tables.items():
                full, part = _window_errors(model, tab, lo, hi)
                out.setdefault(label, {}).setdefault(name, {})[sig] = full
                inside.setdefault(label, {}).setdefault(name, {})[sig] = part
            print(f"  validated {label}/{name} on {len(tables)} signals", flush=True)
    table33 = json.loads((exp_lmn.OUT / "lab_table33.json").read_text())
    check_diff = max(  # consistency with the published Table 3.3 analog (should be ~0)
        abs(out["random-table33"][n][sig]["nrmse"] - table33["models"][n][sig]["nrmse"])
        for n in RETRAIN_MODELS
        for sig in RETRAIN_CHECKS
    )
    return {
        "temperatures": list(LAB_TEMPS),
        "n_train_samples": {k: int(sum(len(t) for t in v)) for k, v in sets.items()}
        | {"random-table33": table33["n_train_samples"]},
        "soc_range_optimal": [lo, hi],
        "tau_s": tau_s,
        "fit_cpu_s": fit_s,
        "design": json.loads((OUT / "design_full.json").read_text()),
        "errors": out,
        "errors_inside_soc_window": inside,
        "stability": stability,
        "max_nrmse_diff_vs_lab_table33": float(check_diff),
    }


def _stability(model: Any) -> dict[str, Any]:
    """The stored bound on Σ_j |a_ij|, the largest sum over the local models, the margin and the
    largest local pole radius (no output feedback: nothing to bound)."""
    from nrmm.battery.models.stability import stability_margin

    net = model.network_
    if net.output_order == 0:
        return {"output_order": 0}
    bound = model.stability_bound_
    largest = float(np.abs(net.theta[:, : net.output_order]).sum(axis=1).max())
    return {
        "output_order": int(net.output_order),
        "bound": bound,
        "largest_l1": largest,
        "margin": None if bound is None else stability_margin(net.theta, net.output_order, bound),
        "largest_pole_radius": float(net.local_spectral_radii().max()),
    }


def stability_markdown(res: dict[str, Any]) -> str:
    """Every retrained model against its stability bound (section "Stable by construction")."""
    head = {"random-table33": "random (Table 3.3 analog)", "random-equal": "random, equal budget",
            "optimal": "optimal DoE"}  # fmt: skip
    lines = [
        "| training | model | bound ρ_max | largest Σ_j abs(a_ij) | margin | largest local pole "
        "radius |",
        "|---|---|---|---|---|---|",
    ]
    for label, models in res["stability"].items():
        for name, st in models.items():
            if st["output_order"] == 0:
                lines.append(f"| {head[label]} | {name} | no output feedback | - | - | - |")
                continue
            margin = st["margin"]
            margin = ("-" if margin is None else "0 (at the bound)" if abs(margin) < 1e-12
                      else f"{margin:.2e}")  # fmt: skip
            lines.append(
                f"| {head[label]} | {name} | {st['bound']:.6f} | {st['largest_l1']:.6f} | "
                f"{margin} | {st['largest_pole_radius']:.6f} |"
            )
    return "\n".join(lines) + "\n"


def _window_errors(model, table, lo: float, hi: float):
    """Error metrics of the free run over the whole signal and over the samples whose SoC lies
    in [lo, hi] (the SoC range the optimal excitation covers); the run itself is not cut."""
    from nrmm.signals import error_metrics

    warm = model.warmup_samples
    y = table["voltage_V"].to_numpy(float)[warm:]
    y_hat = model.simulate(table)[warm:]
    soc = table["soc"].to_numpy(float)[warm:]
    mask = (soc >= lo) & (soc <= hi)
    full = {k: float(v) for k, v in error_metrics(y, y_hat).items()}
    part = {k: float(v) for k, v in error_metrics(y[mask], y_hat[mask]).items()}
    part["fraction_of_samples"] = float(mask.mean())
    return full, part


def retrain_markdown(res: dict[str, Any], key: str = "errors") -> str:
    cols = [c for c in ("random-table33", "random-equal", "optimal") if c in res["errors"]]
    head = {
        "random-table33": "random, 10 T (Table 3.3 analog)",
        "random-equal": "random, 10 T, equal budget",
        "optimal": "optimal DoE, 10 T",
    }
    n = res["n_train_samples"]
    lines = [
        "| model | validation signal | "
        + " | ".join(f"NRMSE % {head[c]} ({n[c]} samples)" for c in cols)
        + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    sigs = list(res[key]["optimal"]["gamma3"])
    for name in RETRAIN_MODELS:
        for sig in sigs:
            vals = [100 * res[key][c][name][sig]["nrmse"] for c in cols]
            cells = [f"{v:.3f}" if v < 100 else f"diverges ({v:.0e})" for v in vals]
            lines.append(f"| {name} | {sig} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _stability_line() -> str:
    """How many local models of Γ1 and Γ2 have an output recursion pole on or outside the unit
    circle (LOLIMOT has no stability constraint; such a model diverges where it dominates)."""
    from nrmm.battery.models.io import load_model

    parts = []
    for k in (1, 2):
        radii = load_model(OUT / f"gamma{k}.json").network_.local_spectral_radii()
        parts.append(
            f"Γ{k}: {int((radii >= 1).sum())} of {radii.size} (largest pole radius "
            f"{radii.max():.4f})"
        )
    return "Local models with a pole radius ≥ 1: " + "; ".join(parts) + "."


def _mae_mV(errors: dict[str, float]) -> str:
    """Mean absolute error in mV; a free run that left the voltage range is named, not printed."""
    mae = 1e3 * errors["mean_abs"]
    return f"{mae:.2f}" if mae < 1e3 else "diverges (free run unstable)"


def write_markdown(result: dict[str, Any]) -> str:
    g1, g2 = result["gamma1"], result["gamma2"]
    d = result["d_criterion_reference"]
    lines = [
        "| model | training signal | training MAE (mV) | validation MAE (mV) | validation NRMSE | "
        "validation max err (mV) |",
        "|---|---|---|---|---|---|",
    ]
    rows = [("Γ1", "step profile", g1), ("Γ2", "optimal excitation", g2)]
    free = OUT / "free_run.json"  # --stage free-run: the same fits with free-run selection
    if free.exists():
        fr = json.loads(free.read_text())
        rows += [
            ("Γ1, free-run selection", "step profile", fr["gamma1"]),
            ("Γ2, free-run selection", "optimal excitation", fr["gamma2"]),
        ]
    controls = result.get("random_control", {}).get("controls", [])
    rows += [(f"Γ2, random control {c['seed']}", "random, the optimal one's bounds and budget",
              c) for c in controls]  # fmt: skip
    for name, label, r in rows:
        lines.append(
            f"| {name} | {label} | {_mae_mV(r['training'])} | {_mae_mV(r['validation'])} | "
            f"{r['validation']['nrmse']:.4f} | {1e3 * r['validation']['max_abs']:.1f} |"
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
    for c in controls:
        lines.append(f"| random control {c['seed']} | {0.01 * c['n_samples']:.0f} | "
                     f"{c['log_det_reference']:.1f} | - |")  # fmt: skip
    lines += [
        "",
        f"Geometric-mean parameter variance, optimal / step: "
        f"{d['geometric_variance_ratio_optimal_vs_step_as_measured']:.3g} as measured, "
        f"{d['geometric_variance_ratio_optimal_vs_step_same_length']:.3g} at equal length.",
    ]
    lines += ["", _stability_line()]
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
    return "\n".join(lines) + "\n"


def run_retrain(force: bool, with_random: bool) -> None:
    """The retrain stage, cached; writes the results page ``doe-retrain`` and prints the tables."""
    name = "retrain_errors" if with_random else "retrain_errors_optimal_only"
    res = _cached(name, force, lambda: retrain_stage(force, with_random))
    lo, hi = res["soc_range_optimal"]
    text = (
        "All validation samples:\n\n"
        + retrain_markdown(res)
        + f"\nOnly the validation samples with SoC in {lo:.3f}..{hi:.3f} (the optimal "
        "excitation's range; same free runs):\n\n"
        + retrain_markdown(res, "errors_inside_soc_window")
        + "\nThe stability bound of every model (Σ_j abs(a_ij) ≤ ρ_max for every local model "
        "bounds the blended free run; a negative margin would violate it):\n\n"
        + stability_markdown(res)
    )
    (OUT.parent / "doe_retrain.md").write_text(text)
    _retrain_plots()
    figures = {
        "doe_fig34.png": "Fig. 3.4 analog: the full-range optimal excitation at 12.5 and 35 °C",
        "doe_retrain_gamma5.png": "Γ5 on the SoC validation signal (25 °C), trained on random "
        "vs optimal excitation",
    }
    page = write_results_page(
        "doe-retrain",
        "The Table 3.3 analog retrained on the optimal excitation",
        text + "\n" + "".join(f"![{c}](img/{f})\n\n" for f, c in figures.items()),
        "python experiments/exp_doe.py --stage retrain" + (" --random-baseline" * with_random),
        figures=[OUT.parent / f for f in figures],
        computed_at=commits_of(res),
    )
    print(f"wrote {page}")
    print(json.dumps({k: v for k, v in res.items() if not k.startswith("errors")}, indent=1))
    print(text)


def _retrain_plots() -> None:
    """Fig. 3.4 analog (the full-range excitation at 12.5 and 35 °C) and Γ5 on the SoC
    validation signal at 25 °C, trained on random vs optimal excitation (cache hits only)."""
    import exp_lmn

    from nrmm.battery.models.io import load_model
    from nrmm.reporting.doe_plots import plot_excitation_temperatures, plot_validation_zoom

    runs = retrain_lab(("optimal", "validation"))
    temps = LAB_TEMPS
    measured = {f"{temps[k]:g} °C": runs["optimal"][k] for k in (0, len(temps) - 1)}
    plot_excitation_temperatures(measured, retrain_design(), OUT.parent / "doe_fig34.png")
    val = runs["validation"][list(RETRAIN_CHECKS).index("SoC validation 25 °C")]
    models = {
        "Γ5, random (Table 3.3 analog)": load_model(exp_lmn.OUT / "lab_gamma5.json"),
        "Γ5, optimal DoE": load_model(OUT / "retrain_full_optimal_gamma5.json"),
    }
    plot_validation_zoom(
        val,
        {name: m.simulate(val) for name, m in models.items()},
        OUT.parent / "doe_retrain_gamma5.png",
        title="SoC validation signal (25 °C), Γ5 trained on random vs optimal excitation",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--stage",
        choices=(
            "lab",
            "all",
            "first",
            "plots",
            "free-run",
            "random-control",
            "retrain-lab",
            "retrain-fit",
            "retrain",
        ),
        default="all",
    )
    parser.add_argument("--force", action="store_true")
    parser.add_argument(
        "--random-baseline",
        action="store_true",
        help="retrain: also measure and fit the equal-budget random baseline (10 more lab runs)",
    )
    parser.add_argument(
        "--parts",
        default="optimal,random,validation",
        help="retrain-lab: which lab runs (comma list of optimal, random, validation)",
    )
    parser.add_argument(
        "--temps", default="", help="retrain-lab: only these temperatures (comma list, °C)"
    )
    parser.add_argument(
        "--fit",
        default="optimal/gamma5",
        help="retrain-fit: LABEL/MODEL pairs to fit (comma list; labels optimal, random-equal)",
    )
    args = parser.parse_args()
    if args.stage == "retrain-lab":  # only the lab runs; two processes fill the cache in parallel
        parts = tuple(p.strip() for p in args.parts.split(","))
        if bad := set(parts) - {"optimal", "random", "validation"}:
            parser.error(f"--parts: unknown {sorted(bad)}")
        retrain_lab(parts, tuple(float(t) for t in args.temps.split(",") if t.strip()))
        return
    if args.stage == "retrain-fit":  # fit some models in this process (both cores: two of them)
        for pair in args.fit.split(","):
            label, _, name = pair.strip().partition("/")
            if label not in ("optimal", "random-equal") or name not in RETRAIN_MODELS:
                parser.error(f"--fit: expected LABEL/MODEL, got {pair!r}")
            part = "optimal" if label == "optimal" else "random"
            retrain_fit(label, name, retrain_lab((part,))[part], args.force)
        return
    if args.stage == "retrain":
        run_retrain(args.force, args.random_baseline)
        return
    if args.stage == "lab":
        tables = measure_fixed()
        print({k: len(v) for k, v in tables.items()})
        return
    if args.stage == "plots":  # redraw from the saved models and the cached lab runs
        import pandas as pd

        from nrmm.battery.models.io import load_model

        design = pd.read_parquet(OUT / "excitation.parquet")

        class _Design:
            def to_frame(self):
                return design

        gammas = [load_model(OUT / f"gamma{k}.json") for k in (1, 2)]
        _plots(measure_fixed(), measure_design_frame(design), _Design(), *gammas)
        return
    if args.stage == "random-control":
        print(json.dumps(_cached("random_control", args.force, random_control_stage), indent=1))
        return
    if args.stage == "free-run":
        print(json.dumps(_cached("free_run", args.force, free_run_stage), indent=1))
        return
    result = _cached("doe", args.force, lambda: stage_all(args.force))
    result["variance"] = _cached("variance", args.force, variance_stage)
    result["random_control"] = _cached("random_control", args.force, random_control_stage)
    text = write_markdown(result)
    figures = {
        "doe_fig37.png": "Fig. 3.7 analog: the optimal excitation and Γ2's output",
        "doe_fig39.png": "Fig. 3.8/3.9 analog: Γ1 and Γ2 on the SoC validation signal",
    }
    page = write_results_page(
        "doe",
        "Optimal design of experiments: step profile against optimal excitation",
        text + "\n" + "".join(f"![{c}](img/{f})\n\n" for f, c in figures.items()),
        "python experiments/exp_doe.py",
        figures=[OUT.parent / f for f in figures if (OUT.parent / f).exists()],
        computed_at=commits_of(result),
    )
    print(json.dumps(result, indent=1))
    print(f"wrote {page}")
    if args.stage == "all":
        run_retrain(args.force, True)  # `make experiments` runs both parts, the baseline too


if __name__ == "__main__":
    main()
