"""Experiment: LMN battery cell models on the real Panasonic cell and the virtual cell.

Stages (each cached as JSON under ``results/experiments/lmn/``; rerun a stage with ``--force``):

* ``panasonic``: Panasonic 18650PF (NCA) drive cycles at 25, 10, 0 °C, 0.1 s. Settings are
  checked on a split of the training files only (train Cycle_1..3, check Cycle_4 of each
  temperature, with and without the output-error refinement); the chosen model and the
  ``ecm2rc`` baseline are then trained on Cycle_1..4 and validated on HWFET (``HWFTa`` at
  25 °C) and NN at each temperature: NRMSE, max and mean absolute error per file, a figure of
  measured vs LMN vs ECM voltage on one validation file, and the results page ``cell-models``.
  ``--part selection|lmn|ecm`` computes one cached part alone (to run them in parallel).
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
from _results import markdown_table, write_results_page

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.features import HYST_COLUMN, RELAX_COLUMN, SOC_COLUMN
from nrmm.battery.models.interpret import lookup_tables
from nrmm.battery.models.io import save_model
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import (
    GAMMA3,
    GAMMA4,
    GAMMA5,
    PANASONIC_18650PF,
    LmnStructure,
    PartitionTerm,
)
from nrmm.signals import c20_capacity_Ah, error_metrics, read_measurement

OUT = Path("results/experiments/lmn")
PANASONIC = Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
PAN_DT = 0.1
PAN_TEMPS = ("25degC", "10degC", "0degC")
PAN_DEFAULT = "preset"  # the candidate the parts "lmn" uses without a selection run
PAN_FIGURE_FILE = ("0degC", "NN")
LAB_TEMPS = tuple(12.5 + 2.5 * k for k in range(10))


# -- helpers ---------------------------------------------------------------------------------
def _cached(name: str, force: bool, compute) -> dict[str, Any]:
    return cached_json(OUT, name, force, compute)


def _errors(model, records) -> dict[str, float]:
    warm = model.warmup_samples
    y = np.concatenate([r["voltage_V"].to_numpy(float)[warm:] for r in records])
    y_hat = np.concatenate([model.simulate(r)[warm:] for r in records])
    return error_metrics(y, y_hat)


def _errors_from_first_load(model, records) -> dict[str, float]:
    """Errors from the first sample under load on: without the rest a record may start with
    (the validation files at 0 and 10 °C begin with 1-2 h at full charge while the cell cools
    from room temperature, a regime the training cycles do not contain)."""
    ys, y_hats = [], []
    for r in records:
        start = max(model.warmup_samples, int(np.argmax(np.abs(r["current_A"].to_numpy()) > 0.1)))
        ys.append(r["voltage_V"].to_numpy(float)[start:])
        y_hats.append(model.simulate(r)[start:])
    return error_metrics(np.concatenate(ys), np.concatenate(y_hats))


def _pan_file(temp: str, name: str) -> Path:
    hits = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    if len(hits) != 1:
        raise FileNotFoundError(f"Panasonic file {temp} {name}: found {hits}")
    return hits[0]


def _pan_records(path: Path, capacity_Ah: float) -> list:
    table = read_measurement(path, capacity_Ah=capacity_Ah)
    return prepare_records(table, PAN_DT, max_gap_s=120.0)


# the earlier ARX preset (output order 5 under the stability bound, refined on the free-run
# error), kept as a candidate so the page shows what feedback-free local models gain
_ARX_PRESET = LmnStructure(
    "panasonic18650pf-arx",
    inputs=(
        InputTerm(SOC_COLUMN, 0),
        InputTerm("current_A", 5, delay=1),
        InputTerm(RELAX_COLUMN, 2, delay=1),
    ),
    partitions=(
        PartitionTerm(SOC_COLUMN, 0.6),
        PartitionTerm("temperature_degC", 0.6, cuts=(5.0, 17.5), splittable=False),
    ),
    description="ARX: Z = [SoC, T cut at 5/17.5 degC], Q = [SoC, current (5), relax (2)]",
)


def _pan_candidates() -> dict[str, tuple[Any, dict[str, Any]]]:
    """Structures and fit settings compared on the training split (name: (structure, kwargs)).

    The first is the default of `nrmm battery identify`; the others vary one of its choices."""
    preset = PANASONIC_18650PF
    soc, temp = preset.partitions
    return {
        "preset": (preset, {}),
        "preset, k_σ 0.6": (
            preset.with_changes(
                partitions=(PartitionTerm(SOC_COLUMN, 0.6), PartitionTerm(temp.column, 0.6))
            ),
            {},
        ),
        "preset + hysteresis": (
            preset.with_changes(
                partitions=(soc, temp, PartitionTerm(HYST_COLUMN, 0.05, (0.0,), 1, False))
            ),
            {},
        ),
        "preset, chamber-temperature cuts": (
            preset.with_changes(
                partitions=(soc, PartitionTerm(temp.column, soc.k_sigma, (5.0, 17.5), 1, False))
            ),
            {},
        ),
        "ARX n = 5 (refined, bounded)": (_ARX_PRESET, {}),
    }


# -- Panasonic -------------------------------------------------------------------------------
def _pan_info(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant

    def capacity() -> dict[str, Any]:
        c20 = read_measurement(
            PANASONIC
            / "25degC"
            / "C20 OCV and 1C discharge tests_start_of_tests"
            / "05-08-17_13.26 C20 OCV Test_C20_25dC.mat"
        )
        taus = {}
        for temp in PAN_TEMPS:
            (hppc,) = sorted(PANASONIC.glob(f"{temp}/5*/*HPPC*.mat"))
            taus[temp] = estimate_relaxation_time_constant(read_measurement(hppc), min_rest_s=60.0)[
                "time_constant_s"
            ]
        return {
            "c20": c20_capacity_Ah(c20),
            "hppc_tau_s": taus,
            "tau_s": float(np.median(list(taus.values()))),
        }

    return _cached("panasonic_capacity", force, capacity)


def _pan_load(names: list[str], cap: float) -> list:
    return [r for t in PAN_TEMPS for n in names for r in _pan_records(_pan_file(t, n), cap)]


def _pan_lmn(structure, cap: float, tau: float, **settings) -> LmnCellModel:
    return LmnCellModel(
        structure, dt_s=PAN_DT, capacity_Ah=cap, relaxation_time_constant_s=tau, **settings
    )


def _pan_selection(force: bool, cap: float, tau: float) -> dict[str, Any]:
    """Train Cycle_1..3, check the held-out Cycle_4 of each temperature (never HWFET/NN).

    Each candidate is cached on its own (``panasonic_selection_<name>.json``)."""

    def candidate(name: str, structure: Any, settings: dict[str, Any]) -> dict[str, Any]:
        train = _pan_load(["Cycle_1", "Cycle_2", "Cycle_3"], cap)
        held = {t: _pan_records(_pan_file(t, "Cycle_4"), cap) for t in PAN_TEMPS}
        model = _pan_lmn(structure, cap, tau, **settings).fit(train)
        stage1 = LmnCellModel.from_parts(
            model.lolimot_network_, model.structure_, cap, tau, model.coulombic_efficiency
        )
        refined = {t: _errors(model, recs) for t, recs in held.items()}
        lolimot = {t: _errors(stage1, recs) for t, recs in held.items()}
        out = {
            "held_out": refined,
            "held_out_lolimot_only": lolimot,
            "mean_nrmse": float(np.mean([e["nrmse"] for e in refined.values()])),
            "mean_nrmse_lolimot_only": float(np.mean([e["nrmse"] for e in lolimot.values()])),
            "fit_cpu_s": model.fit_cpu_s_,
            "refinement": model.refinement_,
            "stability_bound": model.stability_bound_,
            "max_l1": float(model.network_.output_coefficient_l1().max()),
            "n_train_samples": int(sum(len(r) for r in train)),
        }
        print(f"  {name}: held-out mean NRMSE {100 * out['mean_nrmse']:.2f} %", flush=True)
        return out

    def ecm() -> dict[str, Any]:
        train = _pan_load(["Cycle_1", "Cycle_2", "Cycle_3"], cap)
        model = _pan_ecm_model(cap).fit(train)
        held = {t: _errors(model, _pan_records(_pan_file(t, "Cycle_4"), cap)) for t in PAN_TEMPS}
        return {"held_out": held, "mean_nrmse": float(np.mean([e["nrmse"] for e in held.values()]))}

    candidates = {}
    for name, (structure, settings) in _pan_candidates().items():
        candidates[name] = _cached(
            f"panasonic_selection_{_slug(name)}",
            force,
            lambda n=name, s=structure, k=settings: candidate(n, s, k),
        )
    baseline = _cached("panasonic_selection_ecm2rc", force, ecm)
    return {"candidates": candidates, "ecm2rc": baseline}


def _choose(candidates: dict[str, Any], tie_pct: float = 0.05) -> str:
    """The candidate with the lowest mean held-out NRMSE; the default (first) candidate stays
    unless another beats it by more than ``tie_pct`` %-points (smaller differences are within
    the spread between the temperatures' held-out files)."""
    default = next(iter(candidates))
    best = min(candidates, key=lambda k: candidates[k]["mean_nrmse"])
    gain = 100 * (candidates[default]["mean_nrmse"] - candidates[best]["mean_nrmse"])
    return best if gain > tie_pct else default


def _pan_final(force: bool, cap: float, tau: float, chosen: str) -> dict[str, Any]:
    def compute() -> dict[str, Any]:
        train = _pan_load(["Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4"], cap)
        structure, settings = _pan_candidates()[chosen]
        c0 = time.process_time()
        lmn = _pan_lmn(structure, cap, tau, **settings).fit(train)
        fit_cpu = time.process_time() - c0
        save_model(lmn, OUT / "panasonic_lmn.json")
        return {
            "chosen": chosen,
            "n_train_samples": int(sum(len(r) for r in train)),
            "fit_cpu_s": fit_cpu,
            "fit_cpu_parts_s": lmn.fit_cpu_s_,
            "lmn_history": lmn.history_[-1],
            "refinement": lmn.refinement_,
            "stability_bound": lmn.stability_bound_,
            "max_l1": float(lmn.network_.output_coefficient_l1().max()),
        }

    return _cached(f"panasonic_final_lmn_{_slug(chosen)}", force, compute)


def _pan_ecm_model(cap: float) -> Ecm2RcModel:
    """The ecm2rc baseline exactly as before (current dead time 1, nodes 0/10/25 °C)."""
    return Ecm2RcModel(
        dt_s=PAN_DT, capacity_Ah=cap, current_delay=1, temperature_nodes=(0.0, 10.0, 25.0)
    )


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")


def _pan_ecm(force: bool, cap: float) -> dict[str, Any]:
    """The ecm2rc baseline exactly as before (current dead time 1, nodes 0/10/25 °C)."""

    def compute() -> dict[str, Any]:
        train = _pan_load(["Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4"], cap)
        ecm = _pan_ecm_model(cap).fit(train)
        save_model(ecm, OUT / "panasonic_ecm2rc.json")
        return {"ecm_fit": ecm.fit_info_}

    return _cached("panasonic_final_ecm", force, compute)


def _pan_validation_files() -> list[tuple[str, str]]:
    return [(t, n) for t in PAN_TEMPS for n in ("HWFTa" if t == "25degC" else "HWFET", "NN")]


def _pan_validation(force: bool, cap: float, chosen: str) -> dict[str, Any]:
    def compute() -> dict[str, Any]:
        from nrmm.battery.models.io import load_model

        lmn = load_model(OUT / "panasonic_lmn.json")
        ecm = load_model(OUT / "panasonic_ecm2rc.json")
        rows = {}
        for temp, name in _pan_validation_files():
            recs = _pan_records(_pan_file(temp, name), cap)
            rows[f"{temp} {name}"] = {
                "lmn": _errors(lmn, recs),
                "ecm2rc": _errors(ecm, recs),
                "lmn_from_first_load": _errors_from_first_load(lmn, recs),
                "ecm2rc_from_first_load": _errors_from_first_load(ecm, recs),
                "initial_rest_s": float(
                    recs[0]["time_s"].iloc[
                        int(np.argmax(np.abs(recs[0]["current_A"].to_numpy()) > 0.1))
                    ]
                    - recs[0]["time_s"].iloc[0]
                ),
            }
        return {"validation": rows}

    return _cached(f"panasonic_validation_{_slug(chosen)}", force, compute)


def _pan_figure(cap: float, temp: str, name: str) -> Path:
    from matplotlib.figure import Figure

    from nrmm.battery.models.io import load_model

    lmn = load_model(OUT / "panasonic_lmn.json")
    ecm = load_model(OUT / "panasonic_ecm2rc.json")
    recs = _pan_records(_pan_file(temp, name), cap)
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


def stage_panasonic(force: bool, part: str = "all") -> dict[str, Any] | None:
    info = _pan_info(force)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    if part in ("all", "selection"):
        sel = _pan_selection(force, cap, tau)
        chosen = _choose(sel["candidates"])
    else:
        sel, chosen = None, PAN_DEFAULT
    if part == "selection":
        return None
    if part in ("all", "lmn"):
        fin = _pan_final(force, cap, tau, chosen)
    if part in ("all", "ecm"):
        ecm = _pan_ecm(force, cap)
    if part != "all":
        return None
    val = _pan_validation(force, cap, chosen)
    figure = _pan_figure(cap, *PAN_FIGURE_FILE)

    def lookup() -> dict[str, Any]:
        from nrmm.battery.models.io import load_model
        from nrmm.reporting.battery_plots import plot_lookup_tables

        lmn = load_model(OUT / "panasonic_lmn.json")
        ecm_model = load_model(OUT / "panasonic_ecm2rc.json")
        tables = lookup_tables(
            lmn, soc_grid=np.arange(0.1, 0.951, 0.1), temperature_grid_degC=(0.0, 10.0, 25.0)
        )
        plot_lookup_tables(tables, OUT / "panasonic_lookup.png")
        dc = ecm_model.r0_ohm_ + ecm_model.r1_ohm_ + ecm_model.r2_ohm_
        return {
            "lmn": tables,
            "ecm_soc_grid": ecm_model.soc_grid_.tolist(),
            "ecm_temperature_grid_degC": ecm_model.temperature_grid_.tolist(),
            "ecm_dc_resistance_ohm": dc.tolist(),
            "ecm_ocv_V": ecm_model.ocv_V_.tolist(),
        }

    return {
        "info": info,
        "selection": sel,
        "final": {**fin, **ecm, **val, "capacity_Ah": cap, "tau_s": tau},
        "lookup": _cached(f"panasonic_lookup_{_slug(chosen)}", force, lookup),
        "figure": str(figure),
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
        lines += _pan_markdown(pan)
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


def _stability_text(f: dict[str, Any]) -> str:
    if f["max_l1"] == 0.0:
        return "no output feedback: stable by construction."
    return (
        f"stability bound Σ|a| ≤ {f['stability_bound']:.6f}, largest Σ|a| of a local model "
        f"{f['max_l1']:.6f}."
    )


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def _pan_markdown(pan: dict[str, Any]) -> list[str]:
    f, info = pan["final"], pan["info"]
    lines = [
        "## Panasonic 18650PF: choice on the training split (train Cycle_1..3, held-out Cycle_4)",
        "",
        f"Capacity {f['capacity_Ah']:.3f} Ah (C/20), relaxation τ = {f['tau_s']:.1f} s (median of "
        "the HPPC rest estimates "
        + ", ".join(f"{t} {v:.1f} s" for t, v in info["hppc_tau_s"].items())
        + "; used by the relaxation input of the ARX candidate). NRMSE % of the free run on "
        "each temperature's Cycle_4 (never on a validation file); before refinement = the same "
        "fit after LOLIMOT alone.",
        "",
    ]
    rows = []
    for name, c in pan["selection"]["candidates"].items():
        e = c["held_out"]
        rows.append(
            [
                name,
                *(_pct(e[t]["nrmse"]) for t in PAN_TEMPS),
                _pct(c["mean_nrmse"]),
                _pct(c["mean_nrmse_lolimot_only"]),
            ]
        )
    base = pan["selection"]["ecm2rc"]
    rows.append(
        [
            "ecm2rc (baseline)",
            *(_pct(base["held_out"][t]["nrmse"]) for t in PAN_TEMPS),
            _pct(base["mean_nrmse"]),
            "",
        ]
    )
    header = ["candidate", "25 °C", "10 °C", "0 °C", "mean", "mean before refinement"]
    lines += [markdown_table(header, rows), ""]
    lines += [
        f"## Panasonic 18650PF: {f['chosen']} (M = 30) vs ecm2rc, trained on Cycle_1..4 "
        f"({f['n_train_samples']} samples), validated on the drive files",
        "",
        f"LMN fit {f['fit_cpu_s']:.0f} CPU s (LOLIMOT {f['fit_cpu_parts_s']['lolimot']:.0f} s, "
        f"refinement {f['fit_cpu_parts_s']['refinement']:.0f} s, "
        f"{len(f['refinement']) - 1} accepted iterations, the held-out training records "
        "choosing the result); "
        + _stability_text(f)
        + " Free-run errors over every sample after the initial condition.",
        "",
    ]
    rows = []
    for name, row in f["validation"].items():
        a, b = row["lmn"], row["ecm2rc"]
        rows.append(
            [
                name,
                _pct(a["nrmse"]),
                f"{1e3 * a['max_abs']:.0f}",
                f"{1e3 * a['mean_abs']:.1f}",
                _pct(b["nrmse"]),
                f"{1e3 * b['max_abs']:.0f}",
                f"{1e3 * b['mean_abs']:.1f}",
                "yes" if a["nrmse"] <= b["nrmse"] else "no",
                f"{row['initial_rest_s'] / 60:.0f}",
                _pct(row["lmn_from_first_load"]["nrmse"]),
                _pct(row["ecm2rc_from_first_load"]["nrmse"]),
            ]
        )
    header = [
        "file",
        "LMN NRMSE %",
        "LMN max mV",
        "LMN mean mV",
        "ECM NRMSE %",
        "ECM max mV",
        "ECM mean mV",
        "LMN ≤ ECM",
        "initial rest min",
        "LMN % from first load",
        "ECM % from first load",
    ]
    lines += [markdown_table(header, rows), ""]
    lines += [f"![measured vs LMN vs ecm2rc](img/{Path(pan['figure']).name})", ""]
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--stage", choices=("panasonic", "lab", "all"), default="all")
    parser.add_argument("--force", action="store_true")
    parser.add_argument(
        "--part",
        choices=("all", "selection", "lmn", "ecm"),
        default="all",
        help="panasonic: compute (and cache) only one part, e.g. to run them in parallel",
    )
    args = parser.parse_args()
    pan = lab = None
    if args.stage in ("panasonic", "all"):
        if PANASONIC.exists():
            pan = stage_panasonic(args.force, args.part)
            if args.part != "all":
                return 0
        else:
            print(f"skipped: Panasonic data not present at {PANASONIC}")
    if args.stage in ("lab", "all"):
        lab = stage_lab(args.force)
    text = markdown(pan, lab)
    (OUT / "lmn.md").write_text(text)
    if pan is not None:
        write_results_page(
            "cell-models",
            "Battery cell models: LMN vs the 2-RC equivalent circuit",
            "\n".join(_pan_markdown(pan)),
            "python experiments/exp_lmn.py --stage panasonic",
            [Path(pan["figure"])],
        )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
