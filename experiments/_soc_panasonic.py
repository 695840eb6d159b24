"""SoC estimation on the Panasonic 18650PF: the fuzzy observer on the preset LMN against the EKF
on ``ecm2rc`` (stages of ``experiments/exp_soc.py``).

* ``pan-tuning``: models fitted on Cycle_1..3 of 0/10/25 °C (:mod:`_soc_models`); the fuzzy
  observer's process noise (SoC variance ``q`` per sample, slope exponent ``p``), hand-over
  ratio ``h`` and measurement noise (``r`` times the model's voltage error) are chosen on those
  same cycles from 50 %: the smallest mean ``rmse_after_entry`` over the clean files and the
  files under a current offset of ±1 % of full scale (a small ``q`` leans on coulomb counting,
  which an offset drifts), among the settings that stay within the robustness bound (2 %) on
  every faulted file; the start-up updates per sample from 0 %; the chosen settings are checked
  on the held-out Cycle_4 (never on a validation file). The EKF keeps its default SoC process noise.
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
import time
from typing import Any

import numpy as np
from _soc_models import CHECK_CYCLE, PAN_TEMPS, TUNING_CYCLES, pan_records, panasonic_model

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
EKF_Q_SOC = (1e-10,)  # the baseline as it is: the default of EkfSocEstimator
EKF_DEFAULT = (1e-10, 1e-4, 1e-4)
TRACE_POINTS = 1500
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


def voltage_sigma_V(model, records) -> float:
    """The free-run RMSE of ``model`` over ``records``: the observer's measurement noise."""
    warm = model.warmup_samples
    err = np.concatenate(
        [(model.simulate(r) - r["voltage_V"].to_numpy(float))[warm:] for r in records]
    )
    return float(np.sqrt(np.mean(err**2)))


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


def _fault_runs(observer, files) -> list[dict[str, Any]]:
    """The errors on every file under each of :data:`TUNING_FAULTS`."""
    return [
        run(observer, faulty(recs, fault, seed=n), WRONG_INIT)[0]
        for fault in TUNING_FAULTS
        for n, recs in enumerate(files.values())
    ]


def _worst(runs: list[dict[str, Any]]) -> float:
    """The largest ``rmse_after_entry``; infinite when a file does not enter in time."""
    ok = all(r["entered_in_time"] and r["rmse_after_entry"] is not None for r in runs)
    return max(r["rmse_after_entry"] for r in runs) if ok else float("inf")


def _choose(grid: list[dict[str, Any]]) -> dict[str, Any]:
    """The best score over the clean and faulted files among the settings within
    :data:`ROBUST_LIMIT` on every faulted file; without one, the best worst case."""
    robust = [g for g in grid if g["worst_fault"] <= ROBUST_LIMIT]
    if robust:
        return min(robust, key=lambda g: g["score_with_faults"])
    return min(grid, key=lambda g: g["worst_fault"])


def stage_tuning() -> dict[str, Any]:
    lmn, ecm = panasonic_model("lmn", "tuning"), panasonic_model("ecm2rc", "tuning")
    files = {(t, c): pan_records(t, c) for t in PAN_TEMPS for c in TUNING_CYCLES}
    sigma_v = voltage_sigma_V(lmn, [r for recs in files.values() for r in recs])
    grid = []
    for q, p, h, r_scale in itertools.product(FUZZY_Q, FUZZY_P, HANDOVER, R_SCALE):
        setting = {"q": q, "p": p, "h": h, "r_scale": r_scale}
        observer = fuzzy(lmn, sigma_v, setting)
        runs = [run(observer, recs, WRONG_INIT)[0] for recs in files.values()]
        faulted = _fault_runs(observer, files)
        grid.append({**setting, "score": _score(runs), "score_with_faults": _score(runs + faulted),
                     "worst_fault": _worst(faulted), "runs": _brief(files, runs)})  # fmt: skip
        g = grid[-1]
        print(f"fuzzy {setting}: {g['score']:.4f}, with the offsets "
              f"{g['score_with_faults']:.4f}, worst {g['worst_fault']:.4f}")  # fmt: skip
    ekf_grid = []
    for q_soc in EKF_Q_SOC:
        runs = [run(ekf(ecm, q_soc), recs, WRONG_INIT)[0] for recs in files.values()]
        ekf_grid.append({"q_soc": q_soc, "score": _score(runs), "runs": _brief(files, runs)})
        print(f"ekf q {q_soc:g}: {ekf_grid[-1]['score']:.4f}", flush=True)
    best = _choose(grid)
    chosen = {k: best[k] for k in ("q", "p", "h", "r_scale")}
    from_empty = {}  # the start-up iterations: from 0 %, where the OCV is steepest
    for iterations in ITERATIONS:
        observer = fuzzy(lmn, sigma_v, {**chosen, "iterations": iterations})
        runs = [run(observer, recs, 0.0)[0] for recs in files.values()]
        from_empty[iterations] = {"score": _score(runs), "runs": _brief(files, runs)}
        print(f"start-up iterations {iterations} from 0 %: {from_empty[iterations]['score']:.4f}")
    chosen["iterations"] = min(ITERATIONS, key=lambda n: from_empty[n]["score"])
    best_ekf = min(ekf_grid, key=lambda g: g["score"])
    check = {}
    for temp in PAN_TEMPS:
        recs = pan_records(temp, CHECK_CYCLE)
        check[temp] = {
            "fuzzy": run(fuzzy(lmn, sigma_v, chosen), recs, WRONG_INIT)[0],
            "fuzzy_mean_gain": run(fuzzy(lmn, sigma_v, chosen, "mean"), recs, WRONG_INIT)[0],
            "ekf": run(ekf(ecm, best_ekf["q_soc"]), recs, WRONG_INIT)[0],
        }
    return {
        "sigma_v_V": sigma_v,
        "grid": grid,
        "ekf_grid": ekf_grid,
        "chosen": {**chosen, "ekf_q_soc": best_ekf["q_soc"]},
        "from_empty": {str(n): v for n, v in from_empty.items()},
        "check": check,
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


def stage_validation(tuning: dict[str, Any]) -> dict[str, Any]:
    lmn, ecm = panasonic_model("lmn", "final"), panasonic_model("ecm2rc", "final")
    chosen, sigma_v = tuning["chosen"], tuning["sigma_v_V"]
    cases = []
    for temp, name in validation_files():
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
        cases.append(case)
        s50 = case["starts"]["0.5"]
        print(
            f"{temp} {name}: fuzzy {s50['fuzzy']['rmse_after_entry']} "
            f"ekf {s50['ekf']['rmse_after_entry']}",
            flush=True,
        )
    return {"chosen": chosen, "sigma_v_V": sigma_v, "cases": cases,
            "gains": gain_spread(lmn, sigma_v, chosen)}  # fmt: skip


def stage_voltage() -> dict[str, Any]:
    """Free-run voltage RMSE of the final models on the validation files: what each observer's
    correction compares the measurement with."""
    lmn, ecm = panasonic_model("lmn", "final"), panasonic_model("ecm2rc", "final")
    rows = []
    for temp, name in validation_files():
        recs = pan_records(temp, name)
        rows.append({"file": f"{temp} {name}", "lmn_rmse_V": voltage_sigma_V(lmn, recs),
                     "ecm_rmse_V": voltage_sigma_V(ecm, recs)})  # fmt: skip
        print(rows[-1], flush=True)
    return {"rows": rows}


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


# -- the results page -------------------------------------------------------------------------
def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.2f}"


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.0f}"


def _score_text(value: float) -> str:
    return _pct(value) if np.isfinite(value) else "not entered"


def _verdict(ok: bool) -> str:
    return "yes" if ok else "**no**"


def report(results: dict[str, dict[str, Any]], command: str, figure_dir) -> list[str]:
    """Markdown of the three Panasonic stages (those present) and the figure they refer to."""
    from _results import markdown_table

    from nrmm.reporting.soc_plots import plot_soc_runs

    lines: list[str] = []
    tun = results.get("pan-tuning")
    if tun:
        ch = tun["chosen"]
        lines += [
            "### Panasonic 18650PF: tuning on training data",
            "",
            f"`{command} --stage pan-tuning`. Models fitted on Cycle_1..3 at 0/10/25 °C; every "
            "setting scored by the mean RMSE after the first entry into the 2 % band over those "
            "nine files, from SoC 50 % (a file not entering within 300 s disqualifies it). "
            "R from a multiple (r) of the model's free-run voltage RMSE on them, "
            f"{1e3 * tun['sigma_v_V']:.1f} mV. "
            "The same files with a current offset of ±1 % of full scale: a setting is admissible "
            f"when its RMSE after entry stays ≤ {100 * ROBUST_LIMIT:.0f} % on each; the chosen one "
            "has the smallest mean over the clean and the offset files. "
            f"Chosen: fuzzy q = {ch['q']:g} per sample, slope exponent p = {ch['p']:g}, "
            f"hand-over ratio h = {ch['h']:g}, r = {ch['r_scale']:g}, {ch['iterations']} "
            "start-up updates per sample; "
            f"EKF SoC process noise {ch['ekf_q_soc']:g}. "
            "Errors in % SoC.",
            "",
        ]
        rows = [[f"{g['q']:g}", f"{g['p']:g}", f"{g['h']:g}", f"{g['r_scale']:g}",
                 _score_text(g["score"]),
                 _score_text(g["score_with_faults"]), _score_text(g["worst_fault"])]
                for g in tun["grid"]]  # fmt: skip
        rows += [[f"EKF {g['q_soc']:g}", "", "", "", _score_text(g["score"]), "", ""]
                 for g in tun["ekf_grid"]]  # fmt: skip
        header = ["q", "p", "h", "r", "mean RMSE after entry, Cycle_1..3", "mean with ±1 % offset",
                  "worst with ±1 % offset"]  # fmt: skip
        lines += [markdown_table(header, rows), ""]
        rows = [[n, _score_text(v["score"]),
                 str(sum(not r["entered_in_time"] for r in v["runs"]))]
                for n, v in tun["from_empty"].items()]  # fmt: skip
        lines += [
            "Start-up measurement updates per sample at the chosen q, p, h, from SoC 0 % on "
            f"Cycle_1..3 (the OCV is steepest there); chosen: {ch['iterations']}.",
            "",
            markdown_table(
                ["updates", "mean RMSE after entry", "files not entered in 300 s"], rows
            ),
            "",
        ]
        rows = []
        for temp, c in tun["check"].items():
            rows.append([f"{temp} Cycle_4", _pct(c["fuzzy"]["rmse_after_entry"]),
                         _pct(c["fuzzy_mean_gain"]["rmse_after_entry"]),
                         _pct(c["ekf"]["rmse_after_entry"])])  # fmt: skip
        lines += [
            "Held-out training cycle (the tuning models have not seen it):",
            "",
            markdown_table(["file", "fuzzy", "fuzzy, mean gain", "EKF"], rows),
            "",
        ]
    val = results.get("pan-validation")
    if val:
        lines += _validation_lines(val, command)
        panels = []
        for c in val["cases"]:
            if (c["temperature"], c["cycle"]) == ("0degC", "NN"):
                tr = c["traces"]
                panels.append({
                    "title": f"Panasonic {c['temperature']} {c['cycle']} from SoC 50 %",
                    "time_s": tr["fuzzy"]["time_s"], "soc_reference": tr["fuzzy"]["soc_reference"],
                    "estimates": {k: v["soc"] for k, v in tr.items()},
                })  # fmt: skip
        if panels:
            plot_soc_runs(panels, figure_dir / "soc_panasonic.png")
            lines += ["![SoC, Panasonic NN at 0 °C](img/soc_panasonic.png)", ""]
    volt = results.get("pan-voltage")
    if volt:
        rows = [[r["file"], f"{1e3 * r['lmn_rmse_V']:.1f}", f"{1e3 * r['ecm_rmse_V']:.1f}"]
                for r in volt["rows"]]  # fmt: skip
        lines += [
            f"Free-run voltage RMSE of the two models on these files (`{command} --stage "
            "pan-voltage`), mV:",
            "",
            markdown_table(["file", "LMN panasonic18650pf-soc", "ecm2rc"], rows),
            "",
        ]
    rob = results.get("pan-robustness")
    if rob:
        lines += _robustness_lines(rob, command)
    if val or rob:
        lines += _falls_short_lines(val, rob)
    return lines


def _ablation_pairs(val: dict[str, Any]) -> list[tuple[str, list[float], list[float]]]:
    """RMSE after entry from 50 % with the blended and with the mean gains, per file."""

    def rmse(c: dict[str, Any], key: str) -> float:
        return (c["starts"]["0.5"]["fuzzy"] if key == "chosen" else c[key])["rmse_after_entry"]

    cases = val["cases"]
    return [
        ("the chosen observer", [rmse(c, "chosen") for c in cases],
         [rmse(c, "fuzzy_mean_gain") for c in cases]),
        (f"p = {ABLATION_P:g}", [rmse(c, "fuzzy_sloped_validity") for c in cases],
         [rmse(c, "fuzzy_sloped_mean") for c in cases]),
    ]  # fmt: skip


def _falls_short_lines(val: dict[str, Any] | None, rob: dict[str, Any] | None) -> list[str]:
    """The page's "what falls short" of the Panasonic stages, from their results."""
    bullets = []
    if val:
        missed, over, worse, internal = [], 0, 0, []
        for c in val["cases"]:
            for start, pair in c["starts"].items():
                f, e = pair["fuzzy"], pair["ekf"]
                internal.append(f.get("max_soc_internal", float("nan")))
                if _target_met(f, e):
                    continue
                missed.append(f"{c['temperature']} {c['cycle']} from {100 * float(start):.0f} %")
                rmse = f["rmse_after_entry"]
                over += rmse is None or rmse > TARGET
                worse += rmse is None or (e["rmse_after_entry"] is not None
                                          and rmse > e["rmse_after_entry"])  # fmt: skip
        n_runs = sum(len(c["starts"]) for c in val["cases"])
        if missed:
            bullets.append(
                f"- **Validation target missed in {len(missed)} of {n_runs} runs** "
                f"({'; '.join(missed)}): above {100 * TARGET:.0f} % in {over}, above the EKF in "
                f"{worse}. The observer is the LMN's free run corrected, so the LMN's voltage "
                "error on these files (`pan-voltage`) is its limit."
            )
        else:
            bullets.append(f"- The validation target is met in all {n_runs} runs.")
        for what, blended, mean in _ablation_pairs(val):
            apart = max(abs(a - b) for a, b in zip(blended, mean, strict=True))
            better = sum(a < b - SAME for a, b in zip(blended, mean, strict=True))
            bullets.append(
                f"- The blended local gains against their mean ({what}): the same RMSE after "
                "entry on every file (the local gains are equal)."
                if apart < SAME
                else f"- The blended local gains against their mean ({what}): better on {better} "
                f"of {len(mean)} files, RMSE after entry apart by {100 * apart:.2f} % SoC at most."
            )
        bullets.append(
            f"- The internal SoC reached {100 * max(internal):.1f} % at most on these runs (its "
            f"box ends at {100 * (1 + SOC_MARGIN):.0f} %): at rest at full charge the LMN's rest "
            "voltage lies below the measured one, so the correction pushes the state against "
            "the bound."
        )
    if rob:
        failed = [f"{r['file']} {r['fault']}" for r in rob["rows"] if not _robust(r["fuzzy"])]
        nan = sum(not r["fuzzy"]["finite"] for r in rob["rows"])
        text = "; ".join(failed) if failed else "none"
        bullets.append(
            f"- Under the sensor faults {len(failed)} of {len(rob['rows'])} runs exceed "
            f"{100 * ROBUST_LIMIT:.0f} % ({text}); {nan} produced a NaN."
        )
    return ["### What falls short on the Panasonic cell", "", *bullets, ""]


def _robust(f: dict[str, Any]) -> bool:
    """Never NaN, entered, RMSE after entry ≤ :data:`ROBUST_LIMIT`."""
    rmse = f["rmse_after_entry"]
    return bool(f["finite"] and f["entered_in_time"] and rmse is not None and rmse <= ROBUST_LIMIT)


def _target_met(f: dict[str, Any], e: dict[str, Any]) -> bool:
    """Fuzzy entered within 300 s, its RMSE after entry ≤ 1 % and ≤ the EKF's."""
    rmse, rmse_ekf = f["rmse_after_entry"], e["rmse_after_entry"]
    if not f["entered_in_time"] or rmse is None or rmse > TARGET:
        return False
    return rmse_ekf is None or rmse <= rmse_ekf


def _validation_lines(val: dict[str, Any], command: str) -> list[str]:
    from _results import markdown_table

    rows, ablation, worse = [], [], 0
    for c in val["cases"]:
        label = f"{c['temperature']} {c['cycle']}"
        for start, pair in c["starts"].items():
            f, e = pair["fuzzy"], pair["ekf"]
            ok = _target_met(f, e)
            worse += not ok
            rows.append([
                label, f"{100 * float(start):.0f} %", _seconds(f["first_entry_time_s"]),
                _pct(f["rmse_after_entry"]), _pct(f["max_abs_after_entry"]),
                _seconds(e["first_entry_time_s"]), _pct(e["rmse_after_entry"]),
                _pct(e["max_abs_after_entry"]), _verdict(ok),
            ])  # fmt: skip
        ablation.append([
            label, _pct(c["starts"]["0.5"]["fuzzy"]["rmse_after_entry"]),
            _pct(c["fuzzy_mean_gain"]["rmse_after_entry"]),
            _pct(c["fuzzy_sloped_validity"]["rmse_after_entry"]),
            _pct(c["fuzzy_sloped_mean"]["rmse_after_entry"]),
            _pct(c["fuzzy_dissertation_q"]["rmse_after_entry"]),
            _seconds(c["fuzzy_dissertation_q"]["first_entry_time_s"]),
        ])  # fmt: skip
    g = val["gains"]
    k, k_s, b = np.abs(g["k_soc"]), np.abs(g["k_soc_sloped"]), np.abs(g["slopes"])
    header = ["file", "start", "fuzzy entry / s", "fuzzy RMSE", "fuzzy max", "EKF entry / s",
              "EKF RMSE", "EKF max", "target met"]  # fmt: skip
    ablation_header = ["file", "blended local gains", "mean gain",
                       f"p = {ABLATION_P:g}: blended", f"p = {ABLATION_P:g}: mean gain",
                       "Q = I, R = 25000 (dissertation)", "its entry / s"]  # fmt: skip
    return [
        "### Panasonic 18650PF: validation files",
        "",
        f"`{command} --stage pan-validation`. Models fitted on Cycle_1..4; fuzzy observer on "
        "the `panasonic18650pf-soc` LMN with the tuned process noise, EKF on `ecm2rc`. "
        "Entry: first "
        "time within 2 % (s); RMSE / max after entry in % SoC. Target: fuzzy entered within "
        f"300 s, RMSE after entry ≤ the EKF's and ≤ 1 %: missed in {worse} of {len(rows)} runs.",
        "",
        markdown_table(header, rows),
        "",
        "**The blending earns its keep?** The local OCV slopes range "
        f"{b.min():.3g} .. {b.max():.3g} (normalised volt per SoC fraction); the local SoC "
        f"gains of the chosen observer (p = {val['chosen']['p']:g}) {k.min():.3g} .. "
        f"{k.max():.3g} (per normalised volt), with p = {ABLATION_P:g} {k_s.min():.3g} .. "
        f"{k_s.max():.3g} (correlation of |gain| and |slope| {g['slope_gain_correlation']:.2f}). "
        "Ablation from 50 %, RMSE after entry in % SoC, at the chosen q and h, and with "
        f"p = {ABLATION_P:g}:",
        "",
        markdown_table(ablation_header, ablation),
        "",
    ]


def _robustness_lines(rob: dict[str, Any], command: str) -> list[str]:
    from _results import markdown_table

    header = ["file", "fault", "fuzzy entry / s", "fuzzy RMSE", "fuzzy max", "finite",
              "target met"]  # fmt: skip
    rows, failed = [], 0
    for r in rob["rows"]:
        f = r["fuzzy"]
        ok = _robust(f)
        failed += not ok
        rows.append([r["file"], r["fault"], _seconds(f["first_entry_time_s"]),
                     _pct(f["rmse_after_entry"]), _pct(f["max_abs_after_entry"]),
                     "yes" if f["finite"] else "**NaN**",
                     _verdict(ok)])  # fmt: skip
    return [
        "### Panasonic 18650PF: sensor faults",
        "",
        f"`{command} --stage pan-robustness`. The validation files from 50 %, one fault at a "
        "time on the measured signals (offsets of the file's largest current; the stuck "
        "voltage in the middle of the longest record). Target: RMSE after entry ≤ 2 % and never "
        f"a NaN: missed in {failed} of {len(rows)} runs. Errors in % SoC.",
        "",
        markdown_table(header, rows),
        "",
    ]
