"""Experiment: SoC estimation on the real Panasonic 18650PF cell, the virtual cell and module.

Panasonic models: this experiment's own (``experiments/_soc_models.py``): the
``panasonic18650pf`` preset LMN (``_soc_models.OBSERVER_LMN``) and the ``ecm2rc`` baseline,
fitted four times, each on three of Cycle_1..4 (to tune the observers on: each cycle estimated
with the pair that has not seen it), and once on Cycle_1..4 (to estimate the validation files
with), at 0/10/25 °C. Reference SoC: coulomb-counted from the
full charge at the start of each file. The validation files (HWFET/HWFTa, NN) are never used
for fitting or tuning.

Stages (each cached as JSON under ``results/experiments/soc/``, keyed by the stage, the model files
it reads, its settings and the code version; ``--force`` recomputes):

* ``pan-tuning``, ``pan-validation``, ``pan-robustness``: the fuzzy observer against the EKF,
  tuned on training cycles, on the validation files from 50/0/100 %, and under sensor faults
  (``experiments/_soc_panasonic.py``). Plot ``soc_panasonic.png``.
* ``module``: Table 3.4 analog: Σ1..Σ4 on the lab cell's Γ5 for the virtual 192S2P module
  (eight representative-cell classes of a 2 % capacity / 5 % resistance spread), trained on a
  module-level random excitation over the validation's current range (and, for comparison, on
  steps at three current levels), validated on the first 20 min of the module SoC validation
  signal (``experiments/_soc_module.py``).
* ``thermal``: eq. 2.24 fitted on the Panasonic 25 °C Cycle_1/2 records, validated on HWFTa/NN;
  on the virtual cell (known Cell B values) with R_int from the ``lab`` stage's Γ5.
* ``lab``: the virtual LFP cell at 25 °C (Γ5 with M = 10 and ecm2rc fitted on 2000 s of the
  random excitation; the SoC validation signal cut to its first 30 min), from SoC − 30 %.
* ``module-soc``: Fig. 3.20/3.21 analog on the virtual module (the ``module`` stage's data):
  the fuzzy observer on the lab Γ5 through each Σ relation (cell current I / p, cell voltage
  (V − R I − V_off) / n, fitted on the random training set), Q = 0.01 .. 1 from SoC − 30 %, and
  from SoC_init 0 % and 200 %, through the Σ chosen on the training signal. Plot
  ``soc_module.png``.
* ``lab-temps``: the virtual cell at 20, 25, 30 °C (SoC validation, first 15 min), the lab Γ5
  (M = 30, ten temperatures) against the ``lab`` stage's Γ5, Q = 0.01 and 1, from SoC − 30 %.
  Plot ``soc_lab_temps.png``.

Writes ``results/experiments/soc/*.json`` and two results pages, each rewritten only when one of
its stages is run (with every stage of it that has a cached result): the Panasonic stages'
``docs/results/soc.md`` and the others' ``docs/results/soc-lab.md``.
Run: ``python experiments/exp_soc.py [--stage pan-tuning|pan-validation|pan-robustness|lab|
module|thermal|module-soc|lab-temps|all] [--force] [--partial-page]``; a page is written only
when every stage it shows has a result here (else it would lose sections), unless
``--partial-page``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores: threaded BLAS only spins

import _soc_lab_pages as pages
import _soc_module as mod
import _soc_panasonic as pan
import _soc_panasonic_report as pan_report
import numpy as np
from _cache import cached_json, commits_of
from _results import write_results_page
from _soc_models import model_paths

from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors
from nrmm.battery.models.cell import prepare_records
from nrmm.battery.models.io import load_model, save_model
from nrmm.signals import read_measurement

OUT = Path("results/experiments/soc")
MODELS = Path("results/experiments/lmn")
PANASONIC = Path(__file__).resolve().parents[2] / "shared/data/cells/panasonic-18650pf"
PAN_DT = 0.1
WRONG_INIT = 0.5
LAB_CHECK_S = 1800.0
LAB_Q = 0.01  # 100 Hz: ten times the steps per second of the Panasonic data
TRACE_POINTS = 1500
COMMAND = "python experiments/exp_soc.py"


# The model files each stage reads (from exp_lmn.py and from this script's ``lab`` stage): their
# contents are part of the stage's cache key, so a retrained model recomputes what used it.
STAGE_INPUTS: dict[str, tuple[Path, ...]] = {
    "pan-tuning": (),  # its own model files: panasonic_model_inputs() below
    "pan-validation": (),
    "pan-robustness": (),
    "pan-voltage": (),
    "lab": (MODELS / "lab_tau.json",),
    "thermal": (MODELS / "panasonic_lmn.json", OUT / "lab_gamma5.json"),
    "module": (MODELS / "lab_gamma5.json", OUT / "lab_gamma5.json", MODELS / mod.LOWPASS_MODEL),
    "module-soc": (MODELS / "lab_gamma5.json", OUT / "lab_gamma5.json", MODELS / mod.LOWPASS_MODEL),
    "lab-temps": (MODELS / "lab_gamma5.json", OUT / "lab_gamma5.json", MODELS / mod.LOWPASS_MODEL),
}


def pan_settings() -> dict[str, Any]:
    """What the Panasonic stages compute with, beyond the model files (their cache key)."""
    return {"fuzzy_q": pan.FUZZY_Q, "fuzzy_p": pan.FUZZY_P, "handover": pan.HANDOVER,
            "r_scale": pan.R_SCALE,
            "iterations": pan.ITERATIONS,
            "tuning_faults": pan.TUNING_FAULTS, "robust_limit": pan.ROBUST_LIMIT,
            "soc_margin": pan.SOC_MARGIN,
            "ekf_q_soc": pan.EKF_Q_SOC, "starts": pan.STARTS, "faults": pan.FAULTS,
            "wrong_init": pan.WRONG_INIT}  # fmt: skip


def _file_hash(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.exists() else None


def _cached(name: str, force: bool, compute) -> dict[str, Any]:
    inputs = STAGE_INPUTS[name] + (tuple(model_paths()) if name.startswith("pan-") else ())
    config = {"stage": name, "inputs": {str(p): _file_hash(p) for p in inputs}}
    if name.startswith("pan-"):
        config["settings"] = pan_settings()
    if name.startswith("module"):
        config["settings"] = mod.settings()
    return cached_json(OUT, name, force, compute, config)


def _models():
    lmn, ecm = MODELS / "panasonic_lmn.json", MODELS / "panasonic_ecm2rc.json"
    if not (lmn.exists() and ecm.exists()):
        raise SystemExit(
            f"missing {lmn} / {ecm}: run `python experiments/exp_lmn.py --stage panasonic` first"
        )
    return load_model(lmn), load_model(ecm)


def _records(temp: str, name: str, capacity_Ah: float) -> list:
    hits = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    if len(hits) != 1:
        raise FileNotFoundError(f"Panasonic file {temp} {name}: found {hits}")
    table = read_measurement(hits[0], capacity_Ah=capacity_Ah)
    return prepare_records(table, PAN_DT, max_gap_s=120.0)


def _run(
    model, method: str, records, soc_init: float, column: str = "soc", **options
) -> tuple[dict, dict]:
    c0 = time.process_time()
    frame = estimate_records(make_estimator(model, method, **options), records, soc_init)
    cpu = time.process_time() - c0
    errors = {**soc_errors(frame, column=column), "cpu_s": cpu, "n_samples": len(frame)}
    step = max(1, len(frame) // TRACE_POINTS)
    t = frame["time_s"].to_numpy(float)
    trace = {
        "time_s": (t - t[0])[::step].tolist(),
        "soc": frame["soc"].to_numpy(float)[::step].tolist(),
        "soc_internal": frame["soc_internal"].to_numpy(float)[::step].tolist(),
        "soc_reference": frame["soc_reference"].to_numpy(float)[::step].tolist(),
    }
    return errors, trace


def stage_lab() -> dict[str, Any]:
    """Virtual LFP cell at 25 °C: Γ5 (M = 10) and ecm2rc fitted on 2000 s of the random
    excitation, SoC validation signal shortened to its first LAB_CHECK_S seconds."""
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.ecm import Ecm2RcModel
    from nrmm.battery.models.structures import GAMMA5, PartitionTerm
    from nrmm.lab import run_signal

    tau_path = MODELS / "lab_tau.json"
    if tau_path.exists():
        tau = json.loads(tau_path.read_text())["time_constant_s"]
    else:  # exp_lmn.py's estimate (its lab_tau stage), made here when that has not run
        from nrmm.battery.models.features import estimate_relaxation_time_constant

        step = run_signal("step", temperature_degC=25.0, seed=0)
        tau = estimate_relaxation_time_constant(step, min_rest_s=20.0)["time_constant_s"]
    train = run_signal("random", temperature_degC=25.0, seed=105, duration_s=2000.0)
    structure = GAMMA5.with_changes(
        name="gamma5-25degC",
        partitions=(
            PartitionTerm("soc_counted", 0.6),
            PartitionTerm("hyst", 0.05, cuts=(0.0,), splittable=False),
        ),
        n_local_models=10,
    )
    lmn = LmnCellModel(structure, relaxation_time_constant_s=tau).fit(train)
    ecm = Ecm2RcModel().fit(train)
    save_model(lmn, OUT / "lab_gamma5.json")  # reused by the module stage
    check = run_signal("soc-validation", 25.0, seed=0, duration_s=LAB_CHECK_S)
    true_init = float(check["soc"].iloc[0])
    offset = 0.01 * float(np.abs(check["current_A"]).max())
    fuzzy, t_fuzzy = _run(lmn, "fuzzy", [check], true_init - 0.3)
    fuzzy_low_q, t_low_q = _run(lmn, "fuzzy", [check], true_init - 0.3, process_noise=LAB_Q)
    ekf, t_ekf = _run(ecm, "ekf", [check], true_init - 0.3)
    coulomb, t_cc = _run(lmn, "coulomb", [check], true_init, current_offset_A=offset)
    return {
        "train": "random excitation, 25 °C, 2000 s, seed 105",
        "check": f"SoC validation, 25 °C, first {LAB_CHECK_S:.0f} s",
        "capacity_Ah": lmn.capacity_Ah_,
        "true_initial_soc": true_init,
        "initial_soc": true_init - 0.3,
        "current_offset_A": offset,
        "fuzzy": fuzzy,
        "fuzzy_low_q": fuzzy_low_q,
        "lab_q": LAB_Q,
        "lmn_free_run_rmse_V": float(
            np.sqrt(np.mean((lmn.simulate(check) - check["voltage_V"].to_numpy()) ** 2))
        ),
        "ekf": ekf,
        "coulomb_offset": coulomb,
        "traces": {
            "fuzzy Q = 1": t_fuzzy,
            f"fuzzy Q = {LAB_Q:g}": t_low_q,
            "ekf": t_ekf,
            "coulomb +1 %": t_cc,
        },
    }


def stage_thermal() -> dict[str, Any]:
    """Eq. 2.24 on the Panasonic cell at 25 °C: fit on Cycle_1..2, validate on HWFTa and NN."""
    from nrmm.battery.models.thermal import ThermalModel, fit_thermal, lmn_internal_resistance

    lmn, _ = _models()

    def signals(name: str):
        record = max(_records("25degC", name, lmn.capacity_Ah_), key=len)
        i = record["current_A"].to_numpy(float)
        theta = record["temperature_degC"].to_numpy(float)
        soc = np.clip(record["soc"].to_numpy(float), 0.0, 1.0)
        r_int = np.clip(lmn_internal_resistance(lmn, soc, theta, i), 0.0, None)
        return i, theta, record["ambient_degC"].to_numpy(float), r_int

    fits = {}
    for name in ("Cycle_1", "Cycle_2"):
        i, theta, amb, r_int = signals(name)
        fit = fit_thermal(PAN_DT, i, theta, amb, r_int)
        fits[name] = {"c_p_J_K": fit.heat_capacity_J_K, "h_out_W_K": fit.heat_transfer_W_K,
                      **fit.fit_info}  # fmt: skip
    c_p = float(np.mean([f["c_p_J_K"] for f in fits.values()]))
    h = float(np.mean([f["h_out_W_K"] for f in fits.values()]))
    model = ThermalModel(c_p, h)
    checks = {}
    for name in ("HWFTa", "NN"):
        i, theta, amb, r_int = signals(name)
        sim = model.simulate(PAN_DT, i, amb, r_int, initial_degC=theta[0])
        err = sim - theta
        checks[name] = {"rmse_K": float(np.sqrt(np.mean(err**2))),
                        "max_abs_K": float(np.abs(err).max()),
                        "rise_K": float(theta.max() - theta[0])}  # fmt: skip
    virtual = {}
    lab_path = OUT / "lab_gamma5.json"
    if lab_path.exists():  # the virtual cell: true values c_p = 833.34 W·s/K, h_out = 3.686 W/K
        from nrmm.lab import run_signal

        lab_model = load_model(lab_path)
        runs = {
            "random 25 °C, 2000 s": run_signal("random", 25.0, seed=105, duration_s=2000.0),
            f"SoC validation 25 °C, {LAB_CHECK_S:.0f} s": run_signal(
                "soc-validation", 25.0, seed=0, duration_s=LAB_CHECK_S
            ),
        }
        for name, t in runs.items():
            i, theta = t["current_A"].to_numpy(float), t["temperature_degC"].to_numpy(float)
            soc = np.clip(t["soc"].to_numpy(float), 0.0, 1.0)
            r_int = np.clip(lmn_internal_resistance(lab_model, soc, theta, i), 0.0, None)
            fit = fit_thermal(lab_model.dt_s_, i, theta, t["ambient_degC"].to_numpy(float), r_int)
            virtual[name] = {"c_p_J_K": fit.heat_capacity_J_K,
                             "h_out_W_K": fit.heat_transfer_W_K, **fit.fit_info}  # fmt: skip
    return {"fits": fits, "c_p_J_K": c_p, "h_out_W_K": h, "checks": checks, "virtual": virtual}


TEMPS_DEGC = (20.0, 25.0, 30.0)
TEMPS_CHECK_S = 900.0


def stage_module() -> dict[str, Any]:
    """Table 3.4 analog on the virtual 192S2P module (``experiments/_soc_module.py``)."""
    return mod.stage_module(MODELS, OUT)


def stage_module_soc() -> dict[str, Any]:
    """Fig. 3.20/3.21 analog on the virtual 192S2P module (``experiments/_soc_module.py``)."""
    return mod.stage_module_soc(MODELS, OUT, _run, LAB_Q)


def stage_lab_temps() -> dict[str, Any]:
    """The virtual LFP cell at several temperatures: the lab Γ5 of ``exp_lmn.py --stage lab``
    (M = 30, ten temperatures) against this file's ``lab`` Γ5 (M = 10, 25 °C only), on the
    SoC validation signal cut to TEMPS_CHECK_S, from SoC − 30 %."""
    from nrmm.lab import run_signal

    models = {"lab Γ5 M = 30, 10 temperatures": MODELS / "lab_gamma5.json",
              "lab-stage Γ5 M = 10, 25 °C": OUT / "lab_gamma5.json",
              "gamma5-lowpass M = 30, 10 temperatures": MODELS / mod.LOWPASS_MODEL}  # fmt: skip
    loaded = {name: load_model(path) for name, path in models.items() if path.exists()}
    cases = []
    for temp in TEMPS_DEGC:
        check = run_signal("soc-validation", temp, seed=0, duration_s=TEMPS_CHECK_S)
        true_init = float(check["soc"].iloc[0])
        volts = check["voltage_V"].to_numpy(float)
        for name, model in loaded.items():
            free = model.simulate(check)
            warm = model.warmup_samples
            rmse = float(np.sqrt(np.mean((free - volts)[warm:] ** 2)))
            case: dict[str, Any] = {"temperature_degC": temp, "model": name}
            case.update(true_initial_soc=true_init, free_run_rmse_V=rmse)
            traces = {}
            for q in (LAB_Q, 1.0):
                errors, traces[f"Q = {q:g}"] = _run(
                    model, "fuzzy", [check], true_init - 0.3, process_noise=q
                )
                case[f"q_{q:g}"] = errors
            case["traces"] = traces
            cases.append(case)
            low_q = case[f"q_{LAB_Q:g}"]["rmse_after_entry"]
            print(f"{temp} °C {name}: free run {rmse:.4f} V, rmse after entry {low_q}", flush=True)
    return {"check": f"SoC validation, first {TEMPS_CHECK_S:.0f} s, seed 0",
            "models": {k: str(v) for k, v in models.items()}, "cases": cases}  # fmt: skip


def _write_page(slug: str, title: str, text: str, stage: str, results: dict) -> None:
    figures = [p for p in OUT.glob("soc_*.png") if f"img/{p.name}" in text]
    page = write_results_page(
        slug, title, text, f"{COMMAND} --stage {stage}", figures=figures,
        computed_at=commits_of(results),
    )  # fmt: skip
    print(text)
    print(f"wrote {page}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--stage",
        choices=(
            "pan-tuning",
            "pan-validation",
            "pan-robustness",
            "pan-voltage",
            "lab",
            "module",
            "thermal",
            "module-soc",
            "lab-temps",
            "all",
        ),
        default="all",
    )
    parser.add_argument("--force", action="store_true")
    parser.add_argument(
        "--partial-page",
        action="store_true",
        help="write a results page even when some of its stages have no result here",
    )
    args = parser.parse_args()
    stages = {
        "pan-tuning": pan.stage_tuning,
        "pan-validation": lambda: pan.stage_validation(results["pan-tuning"]),
        "pan-robustness": lambda: pan.stage_robustness(results["pan-tuning"]),
        "pan-voltage": pan.stage_voltage,
        "lab": stage_lab,
        "module": stage_module,
        "thermal": stage_thermal,
        "module-soc": stage_module_soc,
        "lab-temps": stage_lab_temps,
    }
    chosen = list(stages) if args.stage == "all" else [args.stage]
    results: dict[str, dict[str, Any]] = {}
    if any(c in chosen for c in ("pan-validation", "pan-robustness")):
        results["pan-tuning"] = _cached("pan-tuning", False, pan.stage_tuning)
    for name in stages:
        if name in chosen or (OUT / f"{name}.json").exists():
            results[name] = _cached(name, args.force and name in chosen, stages[name])
    pan_results = {k: v for k, v in results.items() if k.startswith("pan-")}
    lab_results = {k: v for k, v in results.items() if not k.startswith("pan-")}
    if any(k in chosen for k in pan_results):
        text = "\n".join(pan_report.report(pan_results, COMMAND, OUT)) + "\n"
        _write_page("soc", "SoC estimation on the Panasonic 18650PF", text, args.stage, pan_results)
    missing = [k for k in stages if not k.startswith("pan-") and k not in lab_results]
    if any(k in chosen for k in lab_results) and missing and not args.partial_page:
        print(f"docs/results/soc-lab.md not written: the stages {missing} have no result in {OUT}, "
              "so their sections would be lost; run them or pass --partial-page")  # fmt: skip
    elif any(k in chosen for k in lab_results):
        text = pages.report(
            {k: v for k, v in lab_results.items() if k not in ("module-soc", "lab-temps")},
            COMMAND,
            OUT,
        )
        text += "\n\n" + pages.report_extra(lab_results, COMMAND, OUT, LAB_Q, mod.MODULE_SOC_OFFSET)
        _write_page("soc-lab", "SoC estimation, thermal and module models on the virtual cells",
                    text, args.stage, lab_results)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
