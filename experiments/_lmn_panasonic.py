"""The Panasonic 18650PF stage of ``exp_lmn.py``: the preset LMN against ``ecm2rc`` on a real cell.

Training data: the drive cycles Cycle_1..4 at 25, 10, 0 °C (0.1 s) and each temperature's HPPC
pulse test (10 s discharge pulses at 0.5-6C between 20 min rests, at 13-14 SoC levels). The
drive cycles never rest longer than 30 s; the pulse tests bring the rested voltage at every SoC
and temperature and the relaxation after a pulse. Their 20 min rests are cut to 900 s for the fit
(``LmnCellModel(rest_keep_s=900)``, the default).

Choice of settings on two folds of the training data only (``_lmn_panasonic_selection.py``),
never on a validation file. The chosen model and both ECM baselines are then trained on
everything and validated on HWFET (HWFTa at 25 °C) and NN at each temperature. The data and the
shared helpers are in ``_lmn_panasonic_data.py``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from _lmn_panasonic_data import (
    C20_FILE,
    OUT,
    PAN_TEMPS,
    PANASONIC,
    REST_KEEP_S,
    all_cycles,
    cached,
    errors,
    hppc_file,
    make_ecm,
    make_lmn,
    pan_file,
    pan_records,
    slug,
    training_records,
    weighted_training,
)
from _lmn_panasonic_selection import candidates, choose, held_out_bias, selection

from nrmm.battery.models.cell import trim_training_rests
from nrmm.battery.models.features import SOC_COLUMN
from nrmm.battery.models.interpret import lookup_tables
from nrmm.battery.models.io import load_model, save_model
from nrmm.signals import c20_capacity_Ah, c20_ocv_branches, error_metrics, read_measurement

__all__ = ["OUT", "PANASONIC", "REST_KEEP_S", "cached", "errors", "stage_panasonic",
           "training_records"]  # fmt: skip

PAN_DEFAULT = "preset"  # the candidate the parts "lmn" uses without a selection run
PAN_FIGURE_FILE = ("0degC", "NN")


def _errors_whole_and_from_first_load(model, records) -> tuple[dict, dict]:
    """Errors of one free run per record: over every sample after the initial condition, and
    from the first sample under load on (without the rest a record may start with: the
    validation files at 0 and 10 °C begin with 1-2 h at full charge while the cell cools from
    room temperature, a regime no training file contains)."""
    warm = model.warmup_samples
    ys, y_hats, ys_load, y_hats_load = [], [], [], []
    for r in records:
        y, y_hat = r["voltage_V"].to_numpy(float), model.simulate(r)
        start = max(warm, int(np.argmax(np.abs(r["current_A"].to_numpy()) > 0.1)))
        ys.append(y[warm:])
        y_hats.append(y_hat[warm:])
        ys_load.append(y[start:])
        y_hats_load.append(y_hat[start:])
    whole = error_metrics(np.concatenate(ys), np.concatenate(y_hats))
    return whole, error_metrics(np.concatenate(ys_load), np.concatenate(y_hats_load))


def _pan_info(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant

    def capacity() -> dict[str, Any]:
        c20 = read_measurement(PANASONIC.joinpath(*C20_FILE))
        taus = {
            temp: estimate_relaxation_time_constant(
                read_measurement(hppc_file(temp)), min_rest_s=60.0
            )["time_constant_s"]
            for temp in PAN_TEMPS
        }
        return {
            "c20": c20_capacity_Ah(c20),
            "hppc_tau_s": taus,
            "tau_s": float(np.median(list(taus.values()))),
        }

    return cached("panasonic_capacity", force, capacity)


def _pan_final(force: bool, cap: float, tau: float, chosen: str) -> dict[str, Any]:
    def compute() -> dict[str, Any]:
        structure, settings, pulse_weight = candidates()[chosen]
        train, weights = weighted_training(all_cycles(), None, pulse_weight, cap)
        c0 = time.process_time()
        lmn = make_lmn(structure, cap, tau, **settings).fit(train, record_weights=weights)
        fit_cpu = time.process_time() - c0
        save_model(lmn, OUT / "panasonic_lmn.json")
        return {
            "chosen": chosen,
            "pulse_tests": pulse_weight > 0.0,
            "pulse_weight": pulse_weight,
            "n_train_samples": int(lmn.training_["n_samples"]),
            "fit_cpu_s": fit_cpu,
            "fit_cpu_parts_s": lmn.fit_cpu_s_,
            "refinement": lmn.refinement_,
        }

    return cached(f"panasonic_final_lmn_{slug(chosen)}", force, compute)


ECM_FILES = {
    "ecm2rc": "panasonic_ecm2rc.json",
    "ecm2rc + pulse tests": "panasonic_ecm2rc_pulses.json",
}


def _pan_ecm(force: bool, cap: float) -> dict[str, Any]:
    """Both baselines on all training data: ``ecm2rc`` on the drive cycles (the baseline the
    targets name), ``ecm2rc + pulse tests`` on the LMN's training data."""

    def compute(pulses: bool) -> dict[str, Any]:
        train = training_records(all_cycles(), None if pulses else False, cap)
        ecm = make_ecm(cap).fit(trim_training_rests(train, REST_KEEP_S))
        name = "ecm2rc + pulse tests" if pulses else "ecm2rc"
        save_model(ecm, OUT / ECM_FILES[name])
        return {"ecm_fit": ecm.fit_info_}

    return {
        "ecm2rc": cached("panasonic_final_ecm", force, lambda: compute(False)),
        "ecm2rc + pulse tests": cached("panasonic_final_ecm_pulses", force, lambda: compute(True)),
    }


def _pan_validation_files() -> list[tuple[str, str]]:
    return [(t, n) for t in PAN_TEMPS for n in ("HWFTa" if t == "25degC" else "HWFET", "NN")]


def _pan_validation(force: bool, cap: float, chosen: str) -> dict[str, Any]:
    def compute() -> dict[str, Any]:
        models = {"lmn": load_model(OUT / "panasonic_lmn.json")}
        models |= {name: load_model(OUT / path) for name, path in ECM_FILES.items()}
        rows = {}
        for temp, name in _pan_validation_files():
            recs = pan_records(pan_file(temp, name), cap)
            i0 = recs[0]["current_A"].to_numpy()
            t0 = recs[0]["time_s"].to_numpy()
            row: dict[str, Any] = {}
            for m, model in models.items():
                row[m], row[f"{m}_from_first_load"] = _errors_whole_and_from_first_load(model, recs)
            row["initial_rest_s"] = float(t0[int(np.argmax(np.abs(i0) > 0.1))] - t0[0])
            rows[f"{temp} {name}"] = row
        return {"validation": rows}

    return cached(f"panasonic_validation_{slug(chosen)}", force, compute)


def _pan_figure(cap: float, temp: str, name: str) -> Path:
    from matplotlib.figure import Figure

    lmn = load_model(OUT / "panasonic_lmn.json")
    ecm = load_model(OUT / ECM_FILES["ecm2rc"])
    recs = pan_records(pan_file(temp, name), cap)
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax_v, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    for rec in recs:
        t = rec["time_s"].to_numpy(float) / 3600.0
        y = rec["voltage_V"].to_numpy(float)
        y_l, y_e = lmn.simulate(rec), ecm.simulate(rec)
        step = max(1, t.size // 20000)
        ax_v.plot(t[::step], y[::step], lw=0.6, color="k", label="measured")
        ax_v.plot(t[::step], y_l[::step], lw=0.6, color="C0", label="LMN (free run)")
        ax_v.plot(t[::step], y_e[::step], lw=0.6, color="C1", label="ecm2rc (free run)")
        ax_e.plot(t[::step], 1e3 * (y_l - y)[::step], lw=0.5, color="C0", label="LMN")
        ax_e.plot(t[::step], 1e3 * (y_e - y)[::step], lw=0.5, color="C1", label="ecm2rc")
    ax_v.set_ylabel("voltage / V")
    ax_v.set_title(f"Panasonic 18650PF, {temp} {name} (validation file)")
    ax_v.legend(loc="lower left", fontsize=8)
    ax_e.set_ylabel("error / mV")
    ax_e.set_xlabel("time / h")
    ax_e.legend(loc="lower left", fontsize=8)
    path = OUT / f"panasonic_{temp}_{name}.png"
    fig.savefig(path, dpi=110)
    return path


OCV_SOC = np.round(np.arange(0.1, 0.91, 0.1), 2)


def _c20_branches(table) -> dict[str, list[float]]:
    """The C/20 discharge and charge voltage at ``OCV_SOC`` (a test dated after the 25 and
    10 °C drive cycles; :func:`nrmm.signals.c20_ocv_branches`)."""
    branches = c20_ocv_branches(table, OCV_SOC)
    return {key: branches[key].tolist() for key in ("discharge_V", "charge_V")}


def _ocv_check(lmn_v0_25: np.ndarray, ecm) -> dict[str, Any]:
    table = read_measurement(PANASONIC.joinpath(*C20_FILE))
    branches = _c20_branches(table)
    mean = 0.5 * (np.array(branches["discharge_V"]) + np.array(branches["charge_V"]))
    rows = [list(map(float, ecm.soc_grid_)), ecm.ocv_V_[:, list(ecm.temperature_grid_).index(25.0)]]
    ecm_ocv = np.interp(OCV_SOC, *rows)
    return {
        "soc": OCV_SOC.tolist(),
        **branches,
        "mean_V": mean.tolist(),
        "lmn_v0_V": lmn_v0_25.tolist(),
        "ecm_ocv_V": ecm_ocv.tolist(),
        "lmn_mean_abs_mV": float(1e3 * np.mean(np.abs(lmn_v0_25 - mean))),
        "ecm_mean_abs_mV": float(1e3 * np.mean(np.abs(ecm_ocv - mean))),
    }


def _pan_lookup(force: bool, chosen: str) -> dict[str, Any]:
    def compute() -> dict[str, Any]:
        from nrmm.reporting.battery_plots import plot_lookup_tables

        lmn = load_model(OUT / "panasonic_lmn.json")
        ecm = load_model(OUT / ECM_FILES["ecm2rc"])
        tables = lookup_tables(lmn, soc_grid=OCV_SOC, temperature_grid_degC=(0.0, 10.0, 25.0))
        plot_lookup_tables(tables, OUT / "panasonic_lookup.png")
        return {
            "lmn": tables,
            "ocv_check": _ocv_check(np.asarray(tables["v0_V"])[:, 2], ecm),
            "ecm_soc_grid": ecm.soc_grid_.tolist(),
            "ecm_temperature_grid_degC": ecm.temperature_grid_.tolist(),
            "ecm_dc_resistance_ohm": (ecm.r0_ohm_ + ecm.r1_ohm_ + ecm.r2_ohm_).tolist(),
            "ecm_ocv_V": ecm.ocv_V_.tolist(),
        }

    return cached(f"panasonic_lookup_{slug(chosen)}", force, compute)


def stage_panasonic(force: bool, part: str = "all") -> dict[str, Any] | None:
    info = _pan_info(force)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    sel, chosen = None, PAN_DEFAULT
    if part in ("all", "selection"):
        sel = selection(force, cap, tau)
        chosen = choose(sel)
    if part == "selection":
        return None
    if part in ("all", "lmn"):
        fin = _pan_final(force, cap, tau, chosen)
    if part in ("all", "ecm"):
        ecm = _pan_ecm(force, cap)
    if part != "all":
        return None
    return {
        "info": info,
        "selection": sel,
        "final": {**fin, "ecm": ecm, **_pan_validation(force, cap, chosen), "capacity_Ah": cap},
        "lookup": _pan_lookup(force, chosen),
        "allocation": _pan_allocation(force, cap, chosen),
        "held_out_bias": held_out_bias(force, cap, tau, SOC_BANDS),
        "figure": str(_pan_figure(cap, *PAN_FIGURE_FILE)),
    }


TEMPERATURE_BANDS = ((-50.0, 5.0), (5.0, 17.5), (17.5, 60.0))  # cell °C: the 0/10/25 °C chambers
SOC_BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))


def _pan_allocation(force: bool, cap: float, chosen: str) -> dict[str, Any]:
    """Where LOLIMOT put the final LMN's local models (the cell-temperature band of each
    model's centre, its SoC width), and the mean free-run error by SoC band on the LMN's own
    training drive cycles, against ecm2rc on the same records: a bias that the training data
    itself shows is the structure's, not the validation files'."""

    def compute() -> dict[str, Any]:
        lmn = load_model(OUT / "panasonic_lmn.json")
        ecm = load_model(OUT / ECM_FILES["ecm2rc"])
        net = lmn.network_
        columns = list(net.partition_columns)
        (s_lo, s_hi), (t_lo, t_hi) = (net.scalers[c] for c in columns)
        soc_index, temp_index = columns.index(SOC_COLUMN), 1 - columns.index(SOC_COLUMN)
        lower, upper = np.asarray(net.lower), np.asarray(net.upper)
        centre_t = t_lo + 0.5 * (lower[:, temp_index] + upper[:, temp_index]) * (t_hi - t_lo)
        width_soc = (upper[:, soc_index] - lower[:, soc_index]) * (s_hi - s_lo)
        models = {}
        for lo, hi in TEMPERATURE_BANDS:
            inside = (centre_t >= lo) & (centre_t < hi)
            models[f"{lo:g}..{hi:g}"] = {
                "n_local_models": int(inside.sum()),
                "median_soc_width": float(np.median(width_soc[inside])) if inside.any() else None,
            }
        bias = {}
        for temp in PAN_TEMPS:
            recs = [r for n in all_cycles() for r in pan_records(pan_file(temp, n), cap)]
            soc = np.concatenate([r["soc"].to_numpy(float) for r in recs])
            y = np.concatenate([r["voltage_V"].to_numpy(float) for r in recs])
            rows = {}
            for name, model in (("lmn", lmn), ("ecm2rc", ecm)):
                err = np.concatenate([model.simulate(r) for r in recs]) - y
                rows[name] = [
                    float(1e3 * err[(soc >= a) & (soc < b)].mean())
                    if ((soc >= a) & (soc < b)).sum() > 100
                    else None
                    for a, b in SOC_BANDS
                ]
            bias[temp] = rows
        return {"models": models, "bias_mV": bias}

    return cached(f"panasonic_allocation_{slug(chosen)}", force, compute)
