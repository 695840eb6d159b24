"""The cell part of ``nrmm demo``: bench runs, a cell model identified from one, SoC estimation.

1. **Bench.** The virtual 4.4 Ah LFP cell at 25 °C through the procedure of section 3.1.1: the
   random excitation (training) and the SoC validation signal (validation), each cut to its
   first seconds. The lab caches both (``$NRMM_CACHE``).
2. **Identification.** An LMN (Γ4 with the SoC and hysteresis partition of one chamber
   temperature, few local models) and the ``ecm2rc`` baseline (one temperature node: one
   chamber temperature cannot determine a temperature dependence), fitted on the training run
   and run free on the validation run; NRMSE (eq. 3.1) of each.
3. **SoC estimation** on the validation run from a start :data:`SOC_START_ERROR` off the truth:
   the fuzzy observer on the LMN, the EKF on the ``ecm2rc``. Each estimator's tuning is chosen
   among a few candidates on the **training** run (the same wrong start; lowest RMSE after the
   first entry into the 2 % band), never on the validation run.

The fitted models and the chosen tunings are cached beside the lab runs, keyed by the training
run, the settings and the source of the model and estimator code, so a second demo reuses them.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["LMN_LOCAL_MODELS", "SOC_START_ERROR", "run_cell_part"]

SOC_START_ERROR = -0.2  # the estimators start 20 %-points below the true SoC
LMN_LOCAL_MODELS = 5
_ECM_TEMPERATURE_NODES_DEGC = (25.0,)  # the chamber's; self-heating spans only 2-3 K
_BAND = 0.02
# candidate tunings, chosen on the training run: fuzzy (Q, R) in the LMN's normalised units
# (Q = 1, R = 25000: section 3.7.1), "volts": R from the model's training voltage RMSE;
# EKF SoC process noise per sample with R from the model's training voltage RMSE
_FUZZY_CANDIDATES: tuple[tuple[str, float], ...] = (("Q", 1.0), ("Q", 0.01), ("volts", 1e-12))
_EKF_CANDIDATES = (1e-8, 1e-9, 1e-10)
_DESCRIPTIONS = {
    "lmn": f"LMN: Γ4 inputs, partition SoC × hysteresis, M = {LMN_LOCAL_MODELS}",
    "ecm2rc": "ecm2rc: 2-RC equivalent circuit, one temperature node",
}


def run_cell_part(
    folder: Path,
    train_seconds: float,
    validation_seconds: float,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """Run the cell part into ``folder``; return its summary (figures as file names)."""
    from nrmm.lab import run_signal
    from nrmm.lab.runs import cached_capacity_check
    from nrmm.signals.io import write_parquet

    say("bench: capacity check of the virtual cell (cached after the first run) ...")
    cached_capacity_check()
    say(f"bench: random excitation, {train_seconds:g} s at 25 °C (training) ...")
    train = run_signal("random", 25.0, seed=105, duration_s=train_seconds, progress=True)
    say(f"bench: SoC validation signal, {validation_seconds:g} s at 25 °C ...")
    check = run_signal("soc-validation", 25.0, seed=0, duration_s=validation_seconds, progress=True)
    write_parquet(check, folder / "lab_soc_validation.parquet")
    bench = _bench_summary(folder, train, check)
    say("cell models: LMN and ecm2rc on the training run, tunings of the estimators ...")
    models, tuning = _models_and_tuning(train)
    say("cell models: free run on the validation run ...")
    validation = _validation(folder, models, check)
    say("SoC estimation on the validation run (fuzzy observer, EKF) ...")
    estimation = _estimation(folder, models, tuning, check)
    return {"bench": bench, "models": validation, "estimation": estimation}


def _bench_summary(folder: Path, train: pd.DataFrame, check: pd.DataFrame) -> dict[str, Any]:
    from nrmm.reporting.lab_plots import plot_measurement
    from nrmm.signals import summarize

    plot_measurement(
        check,
        folder / "lab_soc_validation.png",
        title="Virtual 4.4 Ah LFP cell: SoC validation signal at 25 °C",
    )
    runs = {}
    for name, table in (("training: random excitation", train), ("validation: SoC", check)):
        s = summarize(table)
        runs[name] = {
            "duration_s": s["duration_s"],
            "voltage_range_V": s["ranges"]["voltage_V"],
            "current_range_A": s["ranges"]["current_A"],
            "soc_range": [float(table["soc"].min()), float(table["soc"].max())],
            "temperature_rise_K": table.attrs["temperature_rise_K"],
        }
    return {
        "capacity_Ah": check.attrs["capacity_Ah"],
        "runs": runs,
        "figure": "lab_soc_validation.png",
    }


def _structure() -> Any:
    from nrmm.battery.models.structures import GAMMA4, PartitionTerm

    return GAMMA4.with_changes(
        name="gamma4-25degC",
        partitions=(
            PartitionTerm("soc_counted", 0.6),
            PartitionTerm("hyst", 0.05, cuts=(0.0,), splittable=False),
        ),
        n_local_models=LMN_LOCAL_MODELS,
    )


def _models_and_tuning(train: pd.DataFrame) -> tuple[dict[str, Any], dict[str, Any]]:
    """The fitted LMN and ECM and the chosen tunings, from the cache when made before."""
    from nrmm.battery.models.io import load_model, save_model
    from nrmm.lab.runs import RunCache

    cache = RunCache()
    key = cache.key(
        {
            "demo": "cell-models",
            "train": train.attrs.get("cache_key"),
            "structure": _structure().to_dict(),
            "ecm_temperature_nodes_degC": _ECM_TEMPERATURE_NODES_DEGC,
            "start_error": SOC_START_ERROR,
            "fuzzy": _FUZZY_CANDIDATES,
            "ekf": _EKF_CANDIDATES,
            "code": _code_digest(),
        }
    )
    paths = {name: cache.root / f"{key}-{name}.json" for name in ("lmn", "ecm2rc")}
    tuning = cache.load_record(f"{key}-tuning")
    if tuning is not None and all(p.exists() for p in paths.values()):
        return {n: load_model(p) for n, p in paths.items()}, tuning
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.ecm import Ecm2RcModel

    models: dict[str, Any] = {
        "lmn": LmnCellModel(_structure()).fit(train),
        "ecm2rc": Ecm2RcModel(temperature_nodes=list(_ECM_TEMPERATURE_NODES_DEGC)).fit(train),
    }
    tuning = _choose_tunings(models, train)
    for name, path in paths.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        save_model(models[name], path)
    cache.store_record(f"{key}-tuning", tuning)
    return models, tuning


def _code_digest() -> str:
    """A digest of the model and estimator source: a change of either refits."""
    import nrmm.battery

    root = Path(nrmm.battery.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _voltage_rmse(model: Any, table: pd.DataFrame) -> float:
    error = model.simulate(table) - table["voltage_V"].to_numpy(float)
    return float(np.sqrt(np.mean(error**2)))


def _estimator(model: Any, method: str, setting: dict[str, Any]) -> Any:
    """The estimator of ``method`` (``fuzzy``/``ekf``) at a tuning of :func:`_choose_tunings`."""
    if method == "fuzzy":
        from nrmm.battery.estimation.fuzzy import FuzzySocObserver
        from nrmm.battery.estimation.fuzzy_design import ProcessNoise, measurement_noise_from_volts

        if setting["kind"] == "volts":
            return FuzzySocObserver(
                model,
                process_noise=ProcessNoise(soc=setting["q"]),
                measurement_noise=measurement_noise_from_volts(model, setting["r_V"]),
            )
        return FuzzySocObserver(model, process_noise=setting["q"])
    from nrmm.battery.estimation.ekf import EkfSocEstimator

    return EkfSocEstimator(
        model, process_noise=(setting["q"], 1e-4, 1e-4), measurement_noise_V=setting["r_V"]
    )


def _errors(estimator: Any, table: pd.DataFrame) -> tuple[dict[str, Any], pd.DataFrame]:
    from nrmm.battery.estimation.runs import estimate_records, soc_errors

    start = float(table["soc"].iloc[0]) + SOC_START_ERROR
    frame = estimate_records(estimator, [table], start)
    return soc_errors(frame, band=_BAND), frame


def _choose_tunings(models: dict[str, Any], train: pd.DataFrame) -> dict[str, Any]:
    """Each estimator's tuning: the candidate with the lowest :func:`_score` on ``train``."""
    r_lmn, r_ecm = (_voltage_rmse(models[n], train) for n in ("lmn", "ecm2rc"))
    candidates = {
        "fuzzy": [{"kind": k, "q": q, "r_V": r_lmn} for k, q in _FUZZY_CANDIDATES],
        "ekf": [{"kind": "Q", "q": q, "r_V": r_ecm} for q in _EKF_CANDIDATES],
    }
    chosen: dict[str, Any] = {}
    for method, settings in candidates.items():
        model = models["lmn" if method == "fuzzy" else "ecm2rc"]
        scored = []
        for setting in settings:
            errors, _ = _errors(_estimator(model, method, setting), train)
            scored.append(
                {
                    **setting,
                    "train_rmse_after_entry": errors["rmse_after_entry"],
                    "train_entered_in_time": errors["entered_in_time"],
                }
            )
        best = min(range(len(scored)), key=lambda i: _score(scored[i]))
        chosen[method] = {"chosen": scored[best], "candidates": scored}
    return chosen


def _score(row: dict[str, Any]) -> float:
    """Lower is better: the RMSE after the first entry into the band, which must come within
    :data:`nrmm.battery.estimation.runs.ENTRY_LIMIT_S`."""
    value = row["train_rmse_after_entry"]
    return float(value) if row["train_entered_in_time"] and value is not None else math.inf


def _validation(folder: Path, models: dict[str, Any], check: pd.DataFrame) -> dict[str, Any]:
    from nrmm.reporting.battery_plots import plot_validation
    from nrmm.signals import error_metrics

    measured = check["voltage_V"].to_numpy(float)
    t = check["time_s"].to_numpy(float) - float(check["time_s"].iloc[0])
    out: dict[str, Any] = {}
    traces = []
    for name, model in models.items():
        simulated = model.simulate(check)
        metrics = error_metrics(measured, simulated)
        out[name] = {
            "nrmse": metrics["nrmse"],
            "rmse_V": math.sqrt(metrics["mse"]),
            "max_abs_V": metrics["max_abs"],
            "description": _DESCRIPTIONS[name],
        }
        label = f"{name}: NRMSE {100 * metrics['nrmse']:.2f} %"
        traces.append(
            {"name": label, "time_s": t, "measured_V": measured, "simulated_V": simulated}
        )
    plot_validation(traces, folder / "cell_validation.png")
    return {"validation": out, "figure": "cell_validation.png"}


def _estimation(
    folder: Path, models: dict[str, Any], tuning: dict[str, Any], check: pd.DataFrame
) -> dict[str, Any]:
    from nrmm.reporting.soc_plots import plot_soc_runs

    results, estimates = {}, {}
    t = check["time_s"].to_numpy(float)
    for method, model_name in (("fuzzy", "lmn"), ("ekf", "ecm2rc")):
        setting = tuning[method]["chosen"]
        errors, frame = _errors(_estimator(models[model_name], method, setting), check)
        keys = ("rmse", "first_entry_time_s", "rmse_after_entry", "max_abs_after_entry")
        results[method] = {
            **{k: errors[k] for k in keys},
            "final_error": errors["final_error"],
            "model": model_name,
            "tuning": setting,
            "tuning_candidates": tuning[method]["candidates"],
        }
        estimates[f"{method} on {model_name}"] = frame["soc"].to_numpy(float)
    plot_soc_runs(
        [
            {
                "title": f"SoC validation signal, start {100 * SOC_START_ERROR:+.0f} %-points off",
                "time_s": t - t[0],
                "soc_reference": check["soc"].to_numpy(float),
                "estimates": estimates,
            }
        ],
        folder / "soc_estimation.png",
        band=_BAND,
    )
    return {
        "start_error": SOC_START_ERROR,
        "band": _BAND,
        "estimators": results,
        "figure": "soc_estimation.png",
    }
