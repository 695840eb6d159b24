"""The results-page section of the Panasonic stage (``_lmn_panasonic.py``): tables from its
cached results, nothing computed here."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from _lmn_panasonic import REST_KEEP_S, SOC_BANDS, TEMPERATURE_BANDS
from _lmn_panasonic_selection import TIE_PCT, candidates
from _results import markdown_table


def _pct(x: float) -> str:
    return f"{100 * x:.2f}"


def _split_table(fold: dict[str, Any]) -> str:
    checks = list(next(iter(fold["candidates"].values()))["held_out"])
    rows = []
    for name, c in [*fold["candidates"].items(), *fold["baselines"].items()]:
        rows.append(
            [name, *(_pct(c["held_out"][k]["nrmse"]) for k in checks), _pct(c["mean_nrmse"])]
        )
    header = ["candidate", *(k.replace("degC", " °C") for k in checks), "mean"]
    return markdown_table(header, rows)


def _folds_table(sel: dict[str, Any]) -> str:
    """Each candidate's mean held-out NRMSE per fold, and whether it beats the preset on all."""
    folds = list(sel.values())
    names = [*folds[0]["candidates"], *folds[0]["baselines"]]
    preset = [f["candidates"][names[0]]["mean_nrmse"] for f in folds]

    def row(name: str) -> list[str]:
        runs = [{**f["candidates"], **f["baselines"]}[name] for f in folds]
        means = [r["mean_nrmse"] for r in runs]
        drive = [_drive_mean(r) for r in runs]
        gains = [100 * (p - m) for p, m in zip(preset, means, strict=True)]
        if name == names[0]:
            verdict = "(the preset)"
        elif all(g > TIE_PCT for g in gains):
            verdict = "yes"
        else:
            verdict = "no"
        return [
            name,
            *(_pct(m) for m in means),
            *(f"{g:+.2f}" for g in gains),
            verdict,
            *(_pct(d) for d in drive),
        ]

    header = [
        "candidate",
        *(f"{name} mean %" for name in sel),
        *(f"{name} gain on the preset %-points" for name in sel),
        f"lower on both by > {TIE_PCT:.2f}",
        *(f"{name} drive cycles mean %" for name in sel),
    ]
    return markdown_table(header, [row(n) for n in names])


def _drive_mean(run: dict[str, Any]) -> float:
    """Mean held-out NRMSE of a fold's check drive cycles (its check sets without the HPPC)."""
    return float(np.mean([e["nrmse"] for k, e in run["held_out"].items() if "HPPC" not in k]))


def _fold_text(name: str, fold: dict[str, Any]) -> str:
    d = fold["fold"]
    parity = ("even", "odd")
    return (
        f"**{name}**: trained on {', '.join(d['train_cycles'])} and the HPPC levels of "
        f"{parity[d['train_hppc_parity']]} index, checked on {d['check_cycle']} and the HPPC "
        f"levels of {parity[d['check_hppc_parity']]} index."
    )


def _validation_table(f: dict[str, Any]) -> str:
    rows = []
    for name, row in f["validation"].items():
        a, b, c = row["lmn"], row["ecm2rc"], row["ecm2rc + pulse tests"]
        rows.append(
            [
                name,
                _pct(a["nrmse"]),
                f"{1e3 * a['max_abs']:.0f}",
                _pct(b["nrmse"]),
                f"{1e3 * b['max_abs']:.0f}",
                _pct(c["nrmse"]),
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
        "ecm2rc NRMSE %",
        "ecm2rc max mV",
        "ecm2rc + pulse tests NRMSE %",
        "LMN ≤ ecm2rc",
        "initial rest min",
        "LMN % from first load",
        "ecm2rc % from first load",
    ]
    return markdown_table(header, rows)


def panasonic_markdown(pan: dict[str, Any]) -> list[str]:
    f = pan["final"]
    worst = max(row["lmn"]["nrmse"] for row in f["validation"].values())
    wins = sum(row["lmn"]["nrmse"] <= row["ecm2rc"]["nrmse"] for row in f["validation"].values())
    return [
        "## Panasonic 18650PF: choice on two folds of the training data",
        "",
        f"Capacity {f['capacity_Ah']:.3f} Ah (C/20). Each fold trains on three of the four "
        "training drive cycles at 25/10/0 °C and the HPPC pulse tests' SoC levels of one parity "
        f"(rests shortened to their first {REST_KEEP_S:.0f} s and last 10 s), and checks on the "
        "fourth cycle and the HPPC levels of the other parity (whole rests): free-run NRMSE %, "
        "never on a validation file. A candidate replaces the preset only if its mean is lower "
        f"on both folds by more than {TIE_PCT:.2f} %-points. The baselines get the same folds "
        "(`ecm2rc`: drive cycles only, as the targets' baseline).",
        "",
        _folds_table(pan["selection"]),
        "",
        f"Chosen: **{f['chosen']}**.",
        "",
        *(
            line
            for name, fold in pan["selection"].items()
            for line in (_fold_text(name, fold), "", _split_table(fold), "")
        ),
        f"## Panasonic 18650PF: {f['chosen']} (M = {_n_models(f['chosen'])}) vs ecm2rc on the "
        "validation files",
        "",
        f"Trained on Cycle_1..4{_pulses_text(f)} "
        f"({f['n_train_samples']} samples after shortening the rests); LMN fit "
        f"{f['fit_cpu_s']:.0f} CPU s (LOLIMOT {f['fit_cpu_parts_s']['lolimot']:.0f} s, "
        f"refinement {f['fit_cpu_parts_s']['refinement']:.0f} s, "
        f"{len(f['refinement']) - 1} accepted iterations). No output feedback: stable by "
        "construction. Free-run errors over every sample after the initial condition. "
        f"LMN ≤ ecm2rc on {wins} of {len(f['validation'])} files; worst LMN file "
        f"{_pct(worst)} % (target ≤ 2.00 %).",
        "",
        _validation_table(f),
        "",
        f"![measured vs LMN vs ecm2rc](img/{Path(pan['figure']).name})",
        "",
        *_ocv_markdown(
            pan["lookup"]["ocv_check"], candidates()[f["chosen"]][0].ocv_curve is not None
        ),
        *_allocation_markdown(pan["allocation"]),
        *_held_out_bias_markdown(pan["held_out_bias"]),
    ]


def _n_models(name: str) -> int:
    return int(candidates()[name][0].n_local_models)


def _pulses_text(f: dict[str, Any]) -> str:
    weight = f.get("pulse_weight", 1.0 if f["pulse_tests"] else 0.0)
    if weight == 0.0:
        return ""
    return " and all HPPC levels" + ("" if weight == 1.0 else f" (weight {weight:g})")


def _allocation_markdown(alloc: dict[str, Any]) -> list[str]:
    labels = [
        f"below {hi:g}" if lo < -40 else f"{lo:g} and above" if hi > 50 else f"{lo:g}-{hi:g}"
        for lo, hi in TEMPERATURE_BANDS
    ]
    models = [
        [label, str(m["n_local_models"]),
         "-" if m["median_soc_width"] is None else f"{m['median_soc_width']:.2f}"]
        for label, m in zip(labels, alloc["models"].values(), strict=True)
    ]  # fmt: skip
    bands = [f"{a:g}-{min(b, 1.0):g}" for a, b in SOC_BANDS]
    bias = [
        [temp.replace("degC", " °C"), name] + ["-" if v is None else f"{v:+.1f}" for v in values]
        for temp, rows in alloc["bias_mV"].items()
        for name, values in rows.items()
    ]
    return [
        "## Panasonic 18650PF: where the local models are, and the bias they leave",
        "",
        "LOLIMOT halves the local model with the largest error: the cold cell's, whose errors are "
        "largest. Local models of the final LMN by the cell temperature at their centre, and the "
        "median SoC width of each:",
        "",
        markdown_table(["cell temperature °C", "local models", "median SoC width"], models),
        "",
        "Mean free-run error (model − measured, mV) by SoC band on the LMN's own training drive "
        "cycles (Cycle_1..4), against ecm2rc on the same records (its training data too):",
        "",
        markdown_table(["chamber", "model", *bands], bias),
        "",
    ]


def _ocv_markdown(ocv: dict[str, Any], reads_curve: bool) -> list[str]:
    rows = [
        [f"{s:.1f}", *(f"{ocv[k][n]:.4f}" for k in ("discharge_V", "charge_V", "mean_V"))]
        + [f"{1e3 * (ocv[k][n] - ocv['mean_V'][n]):+.1f}" for k in ("lmn_v0_V", "ecm_ocv_V")]
        for n, s in enumerate(ocv["soc"])
    ]
    header = ["SoC", "C/20 discharge V", "C/20 charge V", "mean V", "LMN V0 − mean mV",
              "ecm2rc OCV − mean mV"]  # fmt: skip
    return [
        "## Panasonic 18650PF: the OCV the models hold against the C/20 test (25 °C)",
        "",
        "The LMN's V0 (its steady state at zero current, `interpret.lookup_tables`) and the "
        "ecm2rc's OCV table at 25 °C against the mean of the C/20 discharge and charge branches "
        f"(SoC from the offset-corrected charge). Mean absolute error over SoC 0.1-0.9: LMN "
        f"{ocv['lmn_mean_abs_mV']:.1f} mV, ecm2rc {ocv['ecm_mean_abs_mV']:.1f} mV."
        + (
            " The LMN reads this very curve (each local model scales and offsets it), so for it "
            "the comparison checks what the fit made of the curve, not an independent OCV."
            if reads_curve
            else ""
        ),
        "",
        markdown_table(header, rows),
        "",
    ]


def _held_out_bias_markdown(bias: dict[str, Any]) -> list[str]:
    bands = [f"{a:g}-{min(b, 1.0):g}" for a, b in SOC_BANDS]

    def cell(stats: dict[str, Any] | None) -> str:
        return "-" if stats is None else f"{stats['mean_mV']:+.0f} / {stats['rms_mV']:.0f}"

    lines = [
        "## Panasonic 18650PF: where the held-out drive cycles go wrong",
        "",
        "The preset and ecm2rc as trained in each fold, on the fold's held-out drive cycle: "
        "mean / RMS free-run error (model − measured, mV) by counted-SoC band, and the lowest "
        "SoC the fold's training drive cycles reach at that temperature. "
        "`python experiments/exp_lmn.py --stage panasonic`.",
        "",
    ]
    for fold, rows in bias.items():
        table = [
            [temp.replace("degC", " °C"), f"{r['train_min_soc']:.2f}", name,
             *(cell(s) for s in r[name])]
            for temp, r in rows.items()
            if temp.endswith("degC")  # not the cache's wall_s and provenance
            for name in ("lmn", "ecm2rc")
        ]  # fmt: skip
        lines += [
            f"**{fold}**:",
            "",
            markdown_table(["chamber", "training min SoC", "model", *bands], table),
            "",
        ]
    return lines
