"""Experiment: LMN battery cell models (issue 3) on the real Panasonic cell and the virtual cell.

Stages (each cached as JSON under ``results/experiments/lmn/``; rerun a stage with ``--force``):

* ``panasonic``: Panasonic 18650PF (NCA) drive cycles at 25, 10, 0 °C, 0.1 s. Structure choice
  by held-out error (train Cycle_1..3, check Cycle_4); the chosen preset and the ``ecm2rc``
  baseline are then trained on Cycle_1..4 and validated on HWFET (``HWFTa`` at 25 °C) and NN at
  each temperature: NRMSE, max and mean absolute error per file.
* ``lab``: Table 3.3 analog. Γ3, Γ4, Γ5 (and ``ecm2rc``) trained on the lab's high-dynamic random
  excitation at the ten temperatures 12.5..35 °C (2000 s each, 2·10⁶ samples in all), validated
  on the temperature validation signal and the SoC validation signals at 20, 25, 30 °C;
  MSE and NRMSE per model and signal; Γ5's extracted V0 against the cell's OCV.

Writes ``results/experiments/lmn/*.json``, ``lmn.md`` (the README tables) and plots.
Run: ``python experiments/exp_lmn.py [--stage panasonic|lab|all] [--force]``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores: threaded BLAS only spins

import numpy as np
from _cache import cached_json

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.interpret import lookup_tables
from nrmm.battery.models.io import save_model
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import (
    GAMMA3,
    GAMMA4,
    GAMMA5,
    PANASONIC_18650PF,
    PartitionTerm,
)
from nrmm.signals import c20_capacity_Ah, error_metrics, read_measurement

OUT = Path("results/experiments/lmn")
PANASONIC = Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
PAN_DT = 0.1
PAN_TAU_S = None  # set from the HPPC rests in stage_panasonic
LAB_TEMPS = tuple(12.5 + 2.5 * k for k in range(10))


# -- helpers ---------------------------------------------------------------------------------
def _cached(name: str, force: bool, compute) -> dict[str, Any]:
    return cached_json(OUT, name, force, compute)


def _errors(model, records) -> dict[str, float]:
    warm = model.warmup_samples
    y = np.concatenate([r["voltage_V"].to_numpy(float)[warm:] for r in records])
    y_hat = np.concatenate([model.simulate(r)[warm:] for r in records])
    return error_metrics(y, y_hat)


def _pan_file(temp: str, name: str) -> Path:
    hits = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    if len(hits) != 1:
        raise FileNotFoundError(f"Panasonic file {temp} {name}: found {hits}")
    return hits[0]


def _pan_records(path: Path, capacity_Ah: float) -> list:
    table = read_measurement(path, capacity_Ah=capacity_Ah)
    return prepare_records(table, PAN_DT, max_gap_s=120.0)


def _pan_candidates() -> dict[str, Any]:
    delayed = (
        InputTerm("soc_counted", 1),
        InputTerm("current_A", 5, delay=1),
        InputTerm("relax_A", 3, delay=1),
    )
    soc, hyst = (
        PartitionTerm("soc_counted", 0.6),
        PartitionTerm("hyst", 0.05, cuts=(0.0,), splittable=False),
    )
    t_cut = PartitionTerm("temperature_degC", 0.6, cuts=(5.0, 17.5), splittable=False)
    t_free = PartitionTerm("temperature_degC", 0.6)
    return {
        "gamma5-d1": GAMMA5.with_changes(name="gamma5-d1", inputs=delayed),
        "gamma5-d1-Tcut": GAMMA5.with_changes(
            name="gamma5-d1-Tcut", inputs=delayed, partitions=(soc, hyst, t_cut)
        ),
        "hyst2-split-soc-T": GAMMA5.with_changes(
            name="hyst2-split-soc-T", inputs=delayed, partitions=(soc, hyst, t_free)
        ),
        # the candidate that became the preset PANASONIC_18650PF
        "no-hyst-Tcut": PANASONIC_18650PF.with_changes(name="no-hyst-Tcut"),
    }


# -- Panasonic -------------------------------------------------------------------------------
def stage_panasonic(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant

    def capacity() -> dict[str, Any]:
        c20 = read_measurement(
            PANASONIC
            / "25degC"
            / "C20 OCV and 1C discharge tests_start_of_tests"
            / "05-08-17_13.26 C20 OCV Test_C20_25dC.mat"
        )
        taus = {}
        for temp in ("25degC", "10degC", "0degC"):
            (hppc,) = sorted(PANASONIC.glob(f"{temp}/5*/*HPPC*.mat"))
            taus[temp] = estimate_relaxation_time_constant(read_measurement(hppc), min_rest_s=60.0)[
                "time_constant_s"
            ]
        return {
            "c20": c20_capacity_Ah(c20),
            "hppc_tau_s": taus,
            "tau_s": float(np.median(list(taus.values()))),
        }

    info = _cached("panasonic_capacity", force, capacity)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    temps = ("25degC", "10degC", "0degC")

    def load(names):
        return [r for t in temps for n in names for r in _pan_records(_pan_file(t, n), cap)]

    def selection() -> dict[str, Any]:
        train = load(["Cycle_1", "Cycle_2", "Cycle_3"])
        held = {t: _pan_records(_pan_file(t, "Cycle_4"), cap) for t in temps}
        out = {}
        for name, structure in _pan_candidates().items():
            t0 = time.perf_counter()
            model = LmnCellModel(
                structure, dt_s=PAN_DT, capacity_Ah=cap, relaxation_time_constant_s=tau
            ).fit(train)
            errs = {t: _errors(model, recs) for t, recs in held.items()}
            out[name] = {
                "held_out": errs,
                "mean_nrmse": float(np.mean([e["nrmse"] for e in errs.values()])),
                "fit_s": time.perf_counter() - t0,
                "train_free_run_rmse_V": model.history_[-1]["free_run_rmse_V"],
            }
            print(
                f"  {name}: held-out mean NRMSE {100 * out[name]['mean_nrmse']:.2f} %", flush=True
            )
        return {"candidates": out, "n_train_samples": int(sum(len(r) for r in train))}

    sel = _cached("panasonic_selection", force, selection)
    chosen = min(sel["candidates"], key=lambda k: sel["candidates"][k]["mean_nrmse"])

    def final() -> dict[str, Any]:
        train = load(["Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4"])
        lmn = LmnCellModel(
            _pan_candidates()[chosen], dt_s=PAN_DT, capacity_Ah=cap, relaxation_time_constant_s=tau
        ).fit(train)
        ecm = Ecm2RcModel(
            dt_s=PAN_DT, capacity_Ah=cap, current_delay=1, temperature_nodes=(0.0, 10.0, 25.0)
        ).fit(train)
        save_model(lmn, OUT / "panasonic_lmn.json")
        save_model(ecm, OUT / "panasonic_ecm2rc.json")
        rows = {}
        for temp in temps:
            for name in ("HWFTa" if temp == "25degC" else "HWFET", "NN"):
                recs = _pan_records(_pan_file(temp, name), cap)
                rows[f"{temp} {name}"] = {"lmn": _errors(lmn, recs), "ecm2rc": _errors(ecm, recs)}
        return {
            "chosen": chosen,
            "capacity_Ah": cap,
            "tau_s": tau,
            "validation": rows,
            "n_train_samples": int(sum(len(r) for r in train)),
            "lmn_history": lmn.history_[-1],
            "ecm_fit": ecm.fit_info_,
        }

    fin = _cached("panasonic_final", force, final)

    def lookup() -> dict[str, Any]:
        from nrmm.battery.models.io import load_model
        from nrmm.reporting.battery_plots import plot_lookup_tables

        lmn = load_model(OUT / "panasonic_lmn.json")
        ecm = load_model(OUT / "panasonic_ecm2rc.json")
        tables = lookup_tables(
            lmn, soc_grid=np.arange(0.1, 0.951, 0.1), temperature_grid_degC=(0.0, 10.0, 25.0)
        )
        plot_lookup_tables(tables, OUT / "panasonic_lookup.png")
        dc = ecm.r0_ohm_ + ecm.r1_ohm_ + ecm.r2_ohm_
        return {
            "lmn": tables,
            "ecm_soc_grid": ecm.soc_grid_.tolist(),
            "ecm_temperature_grid_degC": ecm.temperature_grid_.tolist(),
            "ecm_dc_resistance_ohm": dc.tolist(),
            "ecm_ocv_V": ecm.ocv_V_.tolist(),
        }

    return {
        "info": info,
        "selection": sel,
        "final": fin,
        "lookup": _cached("panasonic_lookup", force, lookup),
    }


# -- virtual LFP cell ------------------------------------------------------------------------
def stage_lab(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant
    from nrmm.lab import run_signal

    def tau() -> dict[str, Any]:
        step = run_signal("step", temperature_degC=25.0, seed=0)
        return estimate_relaxation_time_constant(step, min_rest_s=20.0)

    tau_s = _cached("lab_tau", force, tau)["time_constant_s"]
    train = [
        run_signal("random", temperature_degC=t, seed=100 + k, duration_s=2000.0)
        for k, t in enumerate(LAB_TEMPS)
    ]
    structures = {"gamma3": GAMMA3, "gamma4": GAMMA4, "gamma5": GAMMA5, "ecm2rc": None}
    fit_s = {}
    for name, structure in structures.items():  # fit first (resumable: one file per model)
        path = OUT / f"lab_{name}.json"
        if path.exists() and not force:
            continue
        t0 = time.perf_counter()
        if structure is None:
            model: Any = Ecm2RcModel(dt_s=0.01).fit(train)
        else:
            model = LmnCellModel(structure, dt_s=0.01, relaxation_time_constant_s=tau_s).fit(train)
        fit_s[name] = time.perf_counter() - t0
        save_model(model, path)
        print(f"  {name}: fitted in {fit_s[name]:.0f} s", flush=True)

    def errors_on(name: str, temperature: float):
        def compute() -> dict[str, Any]:
            from nrmm.battery.models.io import load_model

            check = run_signal(name, temperature, seed=0)
            return {m: _errors(load_model(OUT / f"lab_{m}.json"), [check]) for m in structures}

        return _cached(f"lab_errors_{name}_{temperature:g}", force, compute)

    def table33() -> dict[str, Any]:
        from nrmm.battery.models.io import load_model

        per_signal = {"temperature validation": errors_on("temperature-validation", 25.0)}
        for t in (25.0, 20.0, 30.0):
            per_signal[f"SoC validation {t:g} °C"] = errors_on("soc-validation", t)
        out: dict[str, Any] = {m: {k: v[m] for k, v in per_signal.items()} for m in structures}
        out["gamma5"]["lookup"] = lookup_tables(
            load_model(OUT / "lab_gamma5.json"), temperature_grid_degC=(15.0, 25.0, 35.0)
        )
        return {
            "tau_s": tau_s,
            "models": out,
            "fit_s": fit_s,
            "n_train_samples": int(sum(len(t) for t in train)),
        }

    return _cached("lab_table33", force, table33)


# -- report ----------------------------------------------------------------------------------
def markdown(pan: dict[str, Any] | None, lab: dict[str, Any] | None) -> str:
    lines: list[str] = []
    if pan is not None:
        f = pan["final"]
        lines += [
            "### Panasonic 18650PF: structure selection (train Cycle_1..3, held-out Cycle_4)",
            "",
            "| candidate | 25 °C NRMSE % | 10 °C | 0 °C | mean |",
            "|---|---|---|---|---|",
        ]
        for name, c in pan["selection"]["candidates"].items():
            e = c["held_out"]
            lines.append(
                f"| {name} | {100 * e['25degC']['nrmse']:.2f} | "
                f"{100 * e['10degC']['nrmse']:.2f} | {100 * e['0degC']['nrmse']:.2f} | "
                f"{100 * c['mean_nrmse']:.2f} |"
            )
        lines += [
            "",
            f"### Panasonic 18650PF: {f['chosen']} (M = 30) vs ecm2rc, trained on "
            f"Cycle_1..4 ({f['n_train_samples']} samples), capacity {f['capacity_Ah']:.3f} Ah, "
            f"τ = {f['tau_s']:.1f} s",
            "",
            "| file | LMN NRMSE % | LMN max mV | LMN mean mV | ECM NRMSE % | ECM max mV | "
            "ECM mean mV |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, row in f["validation"].items():
            a, b = row["lmn"], row["ecm2rc"]
            lines.append(
                f"| {name} | {100 * a['nrmse']:.2f} | {1e3 * a['max_abs']:.0f} | "
                f"{1e3 * a['mean_abs']:.1f} | {100 * b['nrmse']:.2f} | "
                f"{1e3 * b['max_abs']:.0f} | {1e3 * b['mean_abs']:.1f} |"
            )
        if "lookup" in pan:
            lk = pan["lookup"]
            r_dis = np.asarray(lk["lmn"]["r_int_discharge_ohm"])
            v0 = np.asarray(lk["lmn"]["v0_V"])
            dc = np.asarray(lk["ecm_dc_resistance_ohm"])
            lines += [
                "",
                "### Panasonic 18650PF: interpretation (Fig. 2.8 analog), R_int "
                "(discharge branch) and V0 of the LMN; ECM R0+R1+R2 beside",
                "",
                "| SoC | "
                + " | ".join(f"R_int {t:g} °C mΩ" for t in lk["lmn"]["temperature_degC"])
                + " | "
                + " | ".join(f"ECM {t:g} °C mΩ" for t in lk["ecm_temperature_grid_degC"])
                + " | V0 25 °C V |",
                "|---"
                * (2 + len(lk["lmn"]["temperature_degC"]) + len(lk["ecm_temperature_grid_degC"]))
                + "|",
            ]
            soc_e = np.asarray(lk["ecm_soc_grid"])
            for n, soc in enumerate(lk["lmn"]["soc"]):
                ecm_r = [np.interp(soc, soc_e, dc[:, j]) for j in range(dc.shape[1])]
                lines.append(
                    f"| {soc:.1f} | "
                    + " | ".join(f"{1e3 * r:.0f}" for r in r_dis[n])
                    + " | "
                    + " | ".join(f"{1e3 * r:.0f}" for r in ecm_r)
                    + f" | {v0[n, -1]:.3f} |"
                )
    if lab is not None:
        signals = [k for k in next(iter(lab["models"].values())) if k != "lookup"]
        lines += [
            "",
            f"### Table 3.3 analog: virtual LFP cell, {lab['n_train_samples']} training "
            f"samples, τ = {lab['tau_s']:.1f} s",
            "",
            "| signal | model | MSE V² | NRMSE % |",
            "|---|---|---|---|",
        ]
        for sig in signals:
            for name, m in lab["models"].items():
                lines.append(
                    f"| {sig} | {name} | {m[sig]['mse']:.3e} | {100 * m[sig]['nrmse']:.3f} |"
                )
        lk = lab["models"].get("gamma5", {}).get("lookup")
        if lk is not None:
            r_ch, r_dis = np.asarray(lk["r_int_charge_ohm"]), np.asarray(lk["r_int_discharge_ohm"])
            v_ch, v_dis = np.asarray(lk["v0_charge_V"]), np.asarray(lk["v0_discharge_V"])
            temps = lk["temperature_degC"]
            lines += [
                "",
                "### Virtual LFP cell: Γ5 interpretation (Fig. 2.8 analog)",
                "",
                "| SoC | "
                + " | ".join(f"R_int dis {t:g} °C mΩ" for t in temps)
                + " | "
                + " | ".join(f"R_int ch {t:g} °C mΩ" for t in temps)
                + " | V0 dis 25 °C V | V0 ch 25 °C V |",
                "|---" * (3 + 2 * len(temps)) + "|",
            ]
            mid = len(temps) // 2
            for n, soc in enumerate(lk["soc"]):
                if n % 2:
                    continue
                lines.append(
                    f"| {soc:.2f} | "
                    + " | ".join(f"{1e3 * r:.1f}" for r in r_dis[n])
                    + " | "
                    + " | ".join(f"{1e3 * r:.1f}" for r in r_ch[n])
                    + f" | {v_dis[n, mid]:.3f} | {v_ch[n, mid]:.3f} |"
                )
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--stage", choices=("panasonic", "lab", "all"), default="all")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    pan = lab = None
    if args.stage in ("panasonic", "all"):
        if PANASONIC.exists():
            pan = stage_panasonic(args.force)
        else:
            print(f"skipped: Panasonic data not present at {PANASONIC}")
    if args.stage in ("lab", "all"):
        lab = stage_lab(args.force)
    text = markdown(pan, lab)
    (OUT / "lmn.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
