"""Experiment: LMN battery cell models on the real Panasonic cell and the virtual cell.

Stages (each cached as JSON under ``results/experiments/lmn/``; rerun a stage with ``--force``):

* ``panasonic`` (``_lmn_panasonic.py``): Panasonic 18650PF (NCA) drive cycles and HPPC pulse
  tests at 25, 10, 0 °C, 0.1 s. Settings are checked on two folds of the training data only
  (``_lmn_panasonic_selection.py``: a candidate must win on both); the chosen model and the
  ``ecm2rc`` baselines are then trained on all of it and validated on HWFET (``HWFTa`` at
  25 °C) and NN at each temperature: NRMSE and max absolute error per file, a figure of
  measured vs LMN vs ECM voltage on one validation file, and the results page
  ``cell-models``. ``--part selection|lmn|ecm`` computes one cached part alone.
* ``lab``: Table 3.3 analog. Γ3, Γ4, Γ5, ``gamma5-bv`` (Γ5 with the asinh overpotential term)
  and ``ecm2rc`` trained on the lab's high-dynamic random
  excitation at the ten temperatures 12.5..35 °C (2000 s each, 2·10⁶ samples in all), validated
  on the temperature validation signal and the SoC validation signals at 20, 25, 30 °C;
  MSE and NRMSE per model and signal; Γ5's extracted V0 against the cell's OCV.

Writes ``results/experiments/lmn/*.json``, ``lmn.md``, plots and the results pages
``docs/results/cell-models.md`` (Panasonic) and ``docs/results/cell-models-lab.md`` (virtual cell).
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
from _cache import commits_of
from _lmn_panasonic import OUT, PANASONIC, cached, errors, stage_panasonic
from _lmn_panasonic_report import panasonic_markdown
from _results import write_results_page

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.interpret import lookup_tables
from nrmm.battery.models.io import save_model
from nrmm.battery.models.structures import GAMMA3, GAMMA4, GAMMA5, GAMMA5_BV

LAB_TEMPS = tuple(12.5 + 2.5 * k for k in range(10))


# -- virtual LFP cell ------------------------------------------------------------------------
def lab_training_runs(temps: tuple[float, ...] = LAB_TEMPS) -> list:
    """The Table 3.3 analog's training runs at ``temps`` (of :data:`LAB_TEMPS`): the lab's random
    excitation, 2000 s, seed 100 + the temperature's index (cached by the lab)."""
    from nrmm.lab import run_signal

    return [
        run_signal("random", temperature_degC=t, seed=100 + LAB_TEMPS.index(t), duration_s=2000.0)
        for t in temps
    ]


def stage_lab(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant
    from nrmm.lab import run_signal

    def tau() -> dict[str, Any]:
        step = run_signal("step", temperature_degC=25.0, seed=0)
        return estimate_relaxation_time_constant(step, min_rest_s=20.0)

    tau_s = cached("lab_tau", force, tau)["time_constant_s"]
    train = lab_training_runs()
    structures = {"gamma3": GAMMA3, "gamma4": GAMMA4, "gamma5": GAMMA5, "gamma5-bv": GAMMA5_BV,
                  "ecm2rc": None}  # fmt: skip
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
            return {m: errors(load_model(OUT / f"lab_{m}.json"), [check]) for m in structures}

        return cached(f"lab_errors_{name}_{temperature:g}", force, compute)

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

    return cached("lab_table33", force, table33)


# -- report ----------------------------------------------------------------------------------
def markdown(pan: dict[str, Any] | None, lab: dict[str, Any] | None) -> str:
    lines: list[str] = []
    if pan is not None:
        lines += panasonic_markdown(pan)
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
            "\n".join(panasonic_markdown(pan)),
            "python experiments/exp_lmn.py --stage panasonic",
            [Path(pan["figure"])],
            computed_at=commits_of(pan),
        )
    if lab is not None:
        write_results_page(
            "cell-models-lab",
            "Battery cell models on the virtual LFP cell (Table 3.3 analog)",
            markdown(None, lab),
            "python experiments/exp_lmn.py --stage lab",
            computed_at=commits_of(lab),
        )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
