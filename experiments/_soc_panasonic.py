"""SoC estimation on the Panasonic 18650PF: the fuzzy observer on the preset LMN against the EKF
on ``ecm2rc`` (stages of ``experiments/exp_soc.py``).

* ``pan-tuning``: leave one cycle out (:mod:`_soc_models`): each of Cycle_1..4 of 0/10/25 °C
  is estimated with the models fitted on the other three, so the tuning meets the voltage error
  of a model on data it has not seen, as a validation file does. The fuzzy observer's process
  noise (SoC variance ``q`` per sample, slope exponent ``p``), hand-over ratio ``h`` and
  measurement noise (``r`` times the LMNs' pooled held-out voltage error) are chosen on these
  twelve files from 50 %: the smallest mean ``rmse_after_entry`` over the clean files and the
  files under a current offset of ±1 % of full scale (a small ``q`` leans on coulomb counting,
  which an offset drifts), among the settings that stay within the robustness bound (2 %) on
  every faulted file (without one, the smallest worst case); the start-up updates per sample
  from 0 %. Never a validation file. The EKF keeps its default SoC process noise.
* ``pan-validation``: models fitted on Cycle_1..4; HWFET (HWFTa at 25 °C) and NN at each
  temperature from 50 %, 0 % and 100 % (the true start is the full charge); the ablation of the
  blending (every local model gets the mean gain) and the dissertation's tuning (Q = I,
  R = 25000).
* ``pan-robustness``: the same files from 50 % with sensor faults: current offset ±1 % of full
  scale (the file's largest current), gain ±1 %, 10 mV Gaussian voltage noise, 1 % of the
  samples dropped at random, the voltage stuck for 30 s in the middle of the longest record.

The metric everywhere: ``rmse_after_entry`` of :func:`nrmm.battery.estimation.runs.soc_errors`,
the RMSE after the first entry into the 2 % band, which must happen within 300 s
(``entered_in_time``). The reference SoC is coulomb-counted from the full charge at the start
of each file (capacity 2.794 Ah).
"""

from __future__ import annotations

import itertools
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from _soc_models import FINAL_CYCLES, PAN_TEMPS, pan_records, panasonic_model

from nrmm.battery.estimation.ekf import EkfSocEstimator
from nrmm.battery.estimation.fuzzy import (
    FuzzySocObserver,
    ProcessNoise,
    measurement_noise_from_volts,
)
from nrmm.battery.estimation.runs import estimate_records, soc_errors

WRONG_INIT = 0.5
STARTS = (0.5, 0.0, 1.0)
FUZZY_Q = (1e-12, 3e-12, 1e-11, 3e-11)
FUZZY_P = (0.0, 1.0, 2.0)
HANDOVER = (2.0, 4.0)
R_SCALE = (0.5, 1.0, 2.0)  # R from this multiple of the model's voltage error
ITERATIONS = (1, 10)  # start-up measurement updates per sample, chosen from 0 % (a steep slope)
ABLATION_P = 2.0  # the slope exponent of the blending ablation: local gains ∝ the local slope
TUNING_FAULTS = ("offset +1 %", "offset -1 %")
SOC_MARGIN = 0.02  # the box of the internal SoC: [-margin, 1 + margin]
ROBUST_LIMIT = 0.02  # RMSE after entry under a sensor fault, SoC fraction
SAME = 1e-5  # RMSEs closer than this (SoC fraction) count as equal
TARGET = 0.01  # RMSE after entry on a validation file, SoC fraction
MID_RANGE = (0.3, 0.9)  # the reference SoC over which pan-voltage states each model's bias
EKF_Q_SOC = (1e-10,)  # the baseline as it is: the default of EkfSocEstimator
EKF_DEFAULT = (1e-10, 1e-4, 1e-4)
TRACE_POINTS = 1500
WORKERS = min(2, os.cpu_count() or 1)  # processes of the tuning grid and the validation
FAULTS = (
    "none",
    "offset +1 %",
    "offset -1 %",
    "gain +1 %",
    "gain -1 %",
    "noise 10 mV",
    "drop 1 %",
    "stuck 30 s",
)


def validation_files() -> list[tuple[str, str]]:
    return [(t, n) for t in PAN_TEMPS for n in ("HWFTa" if t == "25degC" else "HWFET", "NN")]


def voltage_errors(model, records) -> np.ndarray:
    """The free-run voltage error of ``model`` on ``records`` after each record's warm-up (V)."""
    warm = model.warmup_samples
    return np.concatenate(
        [(model.simulate(r) - r["voltage_V"].to_numpy(float))[warm:] for r in records]
    )


def voltage_sigma_V(model, records) -> float:
    """The free-run RMSE of ``model`` over ``records``: the observer's measurement noise."""
    return float(np.sqrt(np.mean(voltage_errors(model, records) ** 2)))


def fuzzy(model, sigma_v: float, chosen: dict[str, float], blending: str = "validity"):
    """The fuzzy observer with R from ``sigma_v`` (V) times ``chosen["r_scale"]`` and the
    ``chosen`` ``q``, ``p``, ``h`` (and ``iterations``)."""
    r = measurement_noise_from_volts(model, sigma_v * chosen["r_scale"])
    noise = ProcessNoise(soc=chosen["q"], slope_exponent=chosen["p"])
    return FuzzySocObserver(
        model, noise, r, gain_blending=blending, initial_soc_sd=0.3, handover_ratio=chosen["h"],
        soc_margin=SOC_MARGIN, startup_iterations=int(chosen.get("iterations", max(ITERATIONS))),
    )  # fmt: skip


def ekf(model, q_soc: float):
    return EkfSocEstimator(model, process_noise=(q_soc, *EKF_DEFAULT[1:]))


def run(estimator, records, soc_init: float, trace: bool = False, column: str = "soc"):
    c0 = time.process_time()
    frame = estimate_records(estimator, records, soc_init)
    cpu = time.process_time() - c0
    errors = {**soc_errors(frame, column=column), "cpu_s": cpu, "n_samples": len(frame)}
    internal = frame["soc_internal"].to_numpy(float)
    errors["finite"] = bool(np.isfinite(internal).all() and np.isfinite(frame["soc"]).all())
    errors["max_soc_internal"] = float(np.max(internal))
    if not trace:
        return errors, None
    step = max(1, len(frame) // TRACE_POINTS)
    t = frame["time_s"].to_numpy(float)
    return errors, {
        "time_s": (t - t[0])[::step].tolist(),
        "soc": frame["soc"].to_numpy(float)[::step].tolist(),
        "soc_reference": frame["soc_reference"].to_numpy(float)[::step].tolist(),
    }


def _score(runs: list[dict[str, Any]]) -> float:
    """Mean ``rmse_after_entry``; infinite when a file never enters within 300 s."""
    if any(not r["entered_in_time"] for r in runs):
        return float("inf")
    return float(np.mean([r["rmse_after_entry"] for r in runs]))


def _runs(estimators, files, start: float, fault: str | None = None) -> list[dict[str, Any]]:
    """The errors on every file, each estimated by ``estimators[cycle]`` (the one whose model has
    not seen that cycle), with ``fault`` applied (its seed: the file's position)."""
    return [
        run(estimators[c], recs if fault is None else faulty(recs, fault, seed=n), start)[0]
        for n, ((_, c), recs) in enumerate(files.items())
    ]


def _fault_runs(estimators, files) -> list[dict[str, Any]]:
    """The errors on every file under each of :data:`TUNING_FAULTS`."""
    return [r for fault in TUNING_FAULTS for r in _runs(estimators, files, WRONG_INIT, fault)]


def _worst(runs: list[dict[str, Any]]) -> float:
    """The largest ``rmse_after_entry``; infinite when a file does not enter in time."""
    ok = all(r["entered_in_time"] and r["rmse_after_entry"] is not None for r in runs)
    return max(r["rmse_after_entry"] for r in runs) if ok else float("inf")


def _worst_file(files, faulted: list[dict[str, Any]]) -> str:
    """The file and fault of the largest error among ``faulted`` (in :func:`_fault_runs` order)."""
    labels = [f"{t} {c}, {fault}" for fault in TUNING_FAULTS for t, c in files]
    errors = [r["rmse_after_entry"] if r["entered_in_time"] else np.inf for r in faulted]
    return labels[int(np.argmax(errors))]


def _choose(grid: list[dict[str, Any]]) -> dict[str, Any]:
    """The best score over the clean and faulted files among the settings within
    :data:`ROBUST_LIMIT` on every faulted file; without one, the best worst case."""
    robust = [g for g in grid if g["worst_fault"] <= ROBUST_LIMIT]
    if robust:
        return min(robust, key=lambda g: g["score_with_faults"])
    return min(grid, key=lambda g: g["worst_fault"])


_WORKER: dict[str, Any] = {}  # each tuning process's models, files and voltage error


def _tuning_setup() -> tuple[dict, dict, float]:
    """The held-out model pairs (by the cycle they have not seen), the tuning files (Cycle_1..4
    at every temperature) and the pooled voltage error of each LMN on the cycle it has not seen."""
    models = {c: (panasonic_model("lmn", f"without-{c}"), panasonic_model("ecm2rc", f"without-{c}"))
              for c in FINAL_CYCLES}  # fmt: skip
    files = {(t, c): pan_records(t, c) for t in PAN_TEMPS for c in FINAL_CYCLES}
    errors = [voltage_errors(models[c][0], recs) for (_, c), recs in files.items()]
    return models, files, float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))


def _observers(models, sigma_v: float, setting: dict[str, float], blending: str = "validity"):
    return {c: fuzzy(lmn, sigma_v, setting, blending) for c, (lmn, _) in models.items()}


def _score_setting(setting: dict[str, float]) -> dict[str, Any]:
    """One grid point of the tuning: the clean and the offset runs of its observers."""
    if not _WORKER:
        _WORKER["models"], _WORKER["files"], _WORKER["sigma_v"] = _tuning_setup()
    files = _WORKER["files"]
    observers = _observers(_WORKER["models"], _WORKER["sigma_v"], setting)
    runs = _runs(observers, files, WRONG_INIT)
    faulted = _fault_runs(observers, files)
    return {**setting, "score": _score(runs), "score_with_faults": _score(runs + faulted),
            "worst_fault": _worst(faulted), "worst_fault_file": _worst_file(files, faulted),
            "runs": _brief(files, runs)}  # fmt: skip


def _tuning_grid() -> list[dict[str, Any]]:
    """Every setting of the grid scored, on :data:`WORKERS` processes (each loads the
    model and the files once; the grid's order is kept)."""
    settings = [
        {"q": q, "p": p, "h": h, "r_scale": r_scale}
        for q, p, h, r_scale in itertools.product(FUZZY_Q, FUZZY_P, HANDOVER, R_SCALE)
    ]
    with ProcessPoolExecutor(WORKERS) as pool:
        grid = []
        for n, g in enumerate(pool.map(_score_setting, settings), start=1):
            grid.append(g)
            print(f"[{n}/{len(settings)}] fuzzy {settings[n - 1]}: {g['score']:.4f}, with the "
                  f"offsets {g['score_with_faults']:.4f}, worst {g['worst_fault']:.4f}",
                  flush=True)  # fmt: skip
    return grid


def stage_tuning() -> dict[str, Any]:
    models, files, sigma_v = _tuning_setup()
    _WORKER.update(models=models, files=files, sigma_v=sigma_v)  # a forked worker starts with them
    grid = _tuning_grid()
    ekf_grid: list[dict[str, Any]] = []
    for q_soc in EKF_Q_SOC:
        runs = _runs({c: ekf(ecm, q_soc) for c, (_, ecm) in models.items()}, files, WRONG_INIT)
        ekf_grid.append({"q_soc": q_soc, "score": _score(runs), "runs": _brief(files, runs)})
        print(f"ekf q {q_soc:g}: {ekf_grid[-1]['score']:.4f}", flush=True)
    best = _choose(grid)
    chosen = {k: best[k] for k in ("q", "p", "h", "r_scale")}
    # the start-up iterations: from 0 %, where the OCV is steepest
    from_empty: dict[int, dict[str, Any]] = {}
    for iterations in ITERATIONS:
        observers = _observers(models, sigma_v, {**chosen, "iterations": iterations})
        runs = _runs(observers, files, 0.0)
        from_empty[iterations] = {"score": _score(runs), "runs": _brief(files, runs)}
        print(f"start-up iterations {iterations} from 0 %: {from_empty[iterations]['score']:.4f}")
    chosen["iterations"] = min(ITERATIONS, key=lambda n: from_empty[n]["score"])
    best_ekf = min(ekf_grid, key=lambda g: g["score"])
    mean_gain = _runs(_observers(models, sigma_v, chosen, "mean"), files, WRONG_INIT)
    return {
        "sigma_v_V": sigma_v,
        "grid": grid,
        "ekf_grid": ekf_grid,
        "chosen": {**chosen, "ekf_q_soc": best_ekf["q_soc"]},
        "from_empty": {str(n): v for n, v in from_empty.items()},
        "chosen_runs": _brief(files, _runs(_observers(models, sigma_v, chosen), files, WRONG_INIT)),
        "mean_gain_runs": _brief(files, mean_gain),
        "files": [f"{t} {c}" for t, c in files],
    }


def _brief(files, runs) -> list[dict[str, Any]]:
    keys = ("rmse_after_entry", "first_entry_time_s", "entered_in_time", "rmse")
    return [
        {"file": f"{t} {c}", **{k: r[k] for k in keys}}
        for (t, c), r in zip(files, runs, strict=True)
    ]


def gain_spread(model, sigma_v: float, setting: dict[str, float]) -> dict[str, Any]:
    """Local SoC gains and OCV slopes of the chosen observer and with the slope exponent
    :data:`ABLATION_P` (the correlation of the latter's |gain| with the |slope|)."""
    chosen = fuzzy(model, sigma_v, setting).design
    sloped = fuzzy(model, sigma_v, {**setting, "p": ABLATION_P}).design
    k_sloped = sloped.K[:, sloped.soc_index]
    return {
        "slopes": chosen.slopes.tolist(),
        "k_soc": chosen.K[:, chosen.soc_index].tolist(),
        "k_soc_sloped": k_sloped.tolist(),
        "slope_gain_correlation": float(np.corrcoef(np.abs(sloped.slopes), np.abs(k_sloped))[0, 1]),
    }


def _validation_case(job: tuple[str, str, dict[str, Any], float]) -> dict[str, Any]:
    """One validation file: every start, the blending ablation and the dissertation's tuning."""
    temp, name, chosen, sigma_v = job
    lmn, ecm = panasonic_model("lmn", "final"), panasonic_model("ecm2rc", "final")
    recs = pan_records(temp, name)
    case: dict[str, Any] = {"temperature": temp, "cycle": name, "starts": {}}
    for start in STARTS:
        trace = start == WRONG_INIT
        f_err, f_tr = run(fuzzy(lmn, sigma_v, chosen), recs, start, trace)
        e_err, e_tr = run(ekf(ecm, chosen["ekf_q_soc"]), recs, start, trace)
        case["starts"][f"{start:g}"] = {"fuzzy": f_err, "ekf": e_err}
        if trace:
            case["traces"] = {"fuzzy": f_tr, "EKF": e_tr}
    case["fuzzy_mean_gain"] = run(fuzzy(lmn, sigma_v, chosen, "mean"), recs, WRONG_INIT)[0]
    for blending in ("validity", "mean"):  # the blending where the local gains differ
        sloped = fuzzy(lmn, sigma_v, {**chosen, "p": ABLATION_P}, blending)
        case[f"fuzzy_sloped_{blending}"] = run(sloped, recs, WRONG_INIT)[0]
    dissertation = FuzzySocObserver(lmn, 1.0, 25000.0)
    case["fuzzy_dissertation_q"] = run(dissertation, recs, WRONG_INIT)[0]
    s50 = case["starts"]["0.5"]
    print(f"{temp} {name}: fuzzy {s50['fuzzy']['rmse_after_entry']} "
          f"ekf {s50['ekf']['rmse_after_entry']}", flush=True)  # fmt: skip
    return case


def stage_validation(tuning: dict[str, Any]) -> dict[str, Any]:
    lmn = panasonic_model("lmn", "final")
    panasonic_model("ecm2rc", "final")  # fitted here, not in a worker
    chosen, sigma_v = tuning["chosen"], tuning["sigma_v_V"]
    jobs = [(temp, name, chosen, sigma_v) for temp, name in validation_files()]
    with ProcessPoolExecutor(WORKERS) as pool:
        cases = list(pool.map(_validation_case, jobs))
    return {"chosen": chosen, "sigma_v_V": sigma_v, "cases": cases,
            "gains": gain_spread(lmn, sigma_v, chosen)}  # fmt: skip


def _mid_range_bias_V(model, records) -> float:
    """The mean free-run voltage error where the reference SoC lies in :data:`MID_RANGE`."""
    warm = model.warmup_samples
    soc = np.concatenate([r["soc"].to_numpy(float)[warm:] for r in records])
    mid = (soc >= MID_RANGE[0]) & (soc <= MID_RANGE[1])
    return float(np.mean(voltage_errors(model, records)[mid]))


def stage_voltage() -> dict[str, Any]:
    """Free-run voltage RMSE of the final models on the validation files (what each observer's
    correction compares the measurement with) and their mean error over the mid-range SoC (a
    bias the observer's correction turns into an SoC error of bias / OCV slope)."""
    lmn, ecm = panasonic_model("lmn", "final"), panasonic_model("ecm2rc", "final")
    rows = []
    for temp, name in validation_files():
        recs = pan_records(temp, name)
        rows.append({"file": f"{temp} {name}", "lmn_rmse_V": voltage_sigma_V(lmn, recs),
                     "ecm_rmse_V": voltage_sigma_V(ecm, recs),
                     "lmn_bias_V": _mid_range_bias_V(lmn, recs),
                     "ecm_bias_V": _mid_range_bias_V(ecm, recs)})  # fmt: skip
        print(rows[-1], flush=True)
    return {"rows": rows, "mid_range": list(MID_RANGE)}


def faulty(records, fault: str, seed: int):
    """The records with one sensor fault applied to the measured signals (the reference SoC
    column stays the clean one)."""
    rng = np.random.default_rng(seed)
    full_scale = max(float(np.abs(r["current_A"]).max()) for r in records)
    longest = max(range(len(records)), key=lambda n: len(records[n]))
    out = []
    for n, record in enumerate(records):
        r = record.copy()
        r.attrs = dict(record.attrs)
        if fault.startswith("offset"):
            r["current_A"] += (0.01 if "+" in fault else -0.01) * full_scale
        elif fault.startswith("gain"):
            r["current_A"] *= 1.01 if "+" in fault else 0.99
        elif fault == "noise 10 mV":
            r["voltage_V"] += rng.normal(0.0, 0.01, len(r))
        elif fault == "drop 1 %":
            keep = rng.uniform(size=len(r)) >= 0.01
            keep[0] = True
            r = r.loc[keep].reset_index(drop=True)
            r.attrs = dict(record.attrs)
        elif fault == "stuck 30 s" and n == longest:
            start = len(r) // 2
            stop = start + 300
            r.loc[start:stop, "voltage_V"] = float(r["voltage_V"].iloc[start])
        out.append(r)
    return out


def stage_robustness(tuning: dict[str, Any]) -> dict[str, Any]:
    lmn = panasonic_model("lmn", "final")
    chosen, sigma_v = tuning["chosen"], tuning["sigma_v_V"]
    rows = []
    for n_file, (temp, name) in enumerate(validation_files()):
        recs = pan_records(temp, name)
        for n_fault, fault in enumerate(FAULTS):
            damaged = faulty(recs, fault, seed=100 * n_file + n_fault)
            f_err = run(fuzzy(lmn, sigma_v, chosen), damaged, WRONG_INIT)[0]
            rows.append({"file": f"{temp} {name}", "fault": fault, "fuzzy": f_err})
            print(f"{temp} {name} {fault}: {f_err['rmse_after_entry']}", flush=True)
    return {"rows": rows}
