"""``nrmm report STUDY_DIR``: the figures of a study (``nrmm sweep``) in one HTML page.

* **Pareto fronts**: SoC-corrected fuel against NOx and against soot, every run a point,
  coloured by strategy, the non-dominated runs joined (per cycle when the study has several);
* **sensitivity**: SoC-corrected fuel, NOx and soot over each swept parameter, per strategy,
  averaged over the cycles and the other parameters;
* **sizing** (when the study sweeps the battery or the ISG): fuel saving against the
  conventional machine on the same cycle (or, without conventional runs, the corrected fuel)
  over the battery capacity, one line per ISG size.

Failed runs are listed, never plotted; stalled runs are drawn as crosses and never on a front.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nrmm.studies.pareto import pareto_mask

__all__ = ["build_study_report", "is_study_folder"]

FUEL = "fuel_corrected_g"
OBJECTIVES = (("nox_g", "NOx / g per cycle"), ("soot_g", "soot / g per cycle"))


def is_study_folder(folder: str | Path) -> bool:
    """True for an output folder of ``nrmm sweep``."""
    path = Path(folder)
    return (path / "study.json").is_file() and (path / "results.parquet").is_file()


def build_study_report(folder: str | Path, out: str | Path) -> dict[str, Any]:
    """Write ``index.html`` and the PNGs of a study folder into ``out``; return a summary."""
    source = Path(folder)
    table = pd.read_parquet(source / "results.parquet")
    study = json.loads((source / "study.json").read_text())
    target = Path(out)
    target.mkdir(parents=True, exist_ok=True)
    ok = table[table["error"].fillna("") == ""] if "error" in table else table
    failed = table.drop(ok.index)
    params = [p for p in study.get("parameter_paths", []) if f"param:{p}" in table.columns]
    figures = []
    if len(ok):
        figures.append(_plot_pareto(ok, target / "pareto.png"))
        if params:
            figures.append(_plot_sensitivity(ok, params, target / "sensitivity.png"))
        if any(p.startswith(("battery.", "isg.")) for p in params):
            figures.append(_plot_sizing(ok, target / "sizing.png"))
    front = _front_rows(ok)
    (target / "index.html").write_text(_html(study, ok, failed, front, figures))
    summary = {
        "report": str(target / "index.html"),
        "runs": len(table),
        "failed": len(failed),
        "pareto_runs": front["run_id"].tolist() if "run_id" in front else [],
        "figures": figures,
    }
    (target / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _front_rows(ok: pd.DataFrame) -> pd.DataFrame:
    running = ok[~ok.get("stalled", pd.Series(False, index=ok.index)).astype(bool)]
    if running.empty:
        return running
    mask = np.zeros(len(running), dtype=bool)
    for _, part in running.groupby("cycle"):
        sub = pareto_mask(part, [FUEL, "nox_g", "soot_g"])
        mask[running.index.get_indexer(part.index)] = sub
    return running[mask]


def _plot_pareto(ok: pd.DataFrame, path: Path) -> str:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, len(OBJECTIVES))
    stalled = ok.get("stalled", pd.Series(False, index=ok.index)).astype(bool)
    for ax, (column, label) in zip(axes, OBJECTIVES, strict=True):
        for strategy, part in ok.groupby("strategy"):
            run = part[~stalled[part.index]]
            ax.scatter(run[column], run[FUEL], s=22, label=str(strategy))
            bad = part[stalled[part.index]]
            if len(bad):
                ax.scatter(bad[column], bad[FUEL], marker="x", c="k", s=30)
        for _, part in ok[~stalled].groupby("cycle"):
            front = part[pareto_mask(part, [FUEL, column])].sort_values(column)
            ax.plot(front[column], front[FUEL], "k-", lw=0.8, alpha=0.6)
        ax.set_xlabel(label)
        ax.set_ylabel("fuel at equal SoC / g per cycle")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Pareto fronts (line: non-dominated runs per cycle; x: stalled)")
    fig.savefig(path, dpi=110)
    return path.name


def _plot_sensitivity(ok: pd.DataFrame, params: list[str], path: Path) -> str:
    from matplotlib.figure import Figure

    rows = ((FUEL, "fuel at equal SoC / g"), ("nox_g", "NOx / g"), ("soot_g", "soot / g"))
    fig = Figure(figsize=(3.6 * len(params) + 1, 8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(rows), len(params), squeeze=False))
    for j, p in enumerate(params):
        column = f"param:{p}"
        numeric = pd.to_numeric(ok[column], errors="coerce")
        for strategy, part in ok[numeric.notna()].groupby("strategy"):
            x = pd.to_numeric(part[column])
            for i, (metric, label) in enumerate(rows):
                mean = part.groupby(x)[metric].mean()
                axes[i, j].plot(mean.index, mean.to_numpy(), "o-", label=str(strategy))
                axes[i, j].set_ylabel(label)
        axes[-1, j].set_xlabel(p)
    axes[0, 0].legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle("Sensitivity (mean over cycles and the other parameters)")
    fig.savefig(path, dpi=110)
    return path.name


def _plot_sizing(ok: pd.DataFrame, path: Path) -> str:
    from matplotlib.figure import Figure

    data = ok.copy()
    n_parallel = pd.to_numeric(data.get("param:battery.n_parallel", 2), errors="coerce")
    cell_Ah = pd.to_numeric(data.get("param:battery.cell_capacity_Ah", 4.4), errors="coerce")
    data["battery_Ah"] = n_parallel * cell_Ah
    data["isg_kW"] = pd.to_numeric(data.get("param:isg.peak_power_kW", 120.0), errors="coerce")
    conventional = data[data["strategy"] == "conventional"].groupby("cycle")[FUEL].mean()
    hybrid = data[data["strategy"] != "conventional"]
    if len(conventional):
        base = hybrid["cycle"].map(conventional)
        hybrid = hybrid.assign(metric=100.0 * (1.0 - hybrid[FUEL] / base))
        ylabel = "fuel saving vs conventional / %"
    else:
        hybrid = hybrid.assign(metric=hybrid[FUEL])
        ylabel = "fuel at equal SoC / g"
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for (strategy, isg), part in hybrid.groupby(["strategy", "isg_kW"]):
        mean = part.groupby("battery_Ah")["metric"].mean()
        ax.plot(mean.index, mean.to_numpy(), "o-", label=f"{strategy}, ISG {isg:g} kW")
    ax.set_xlabel("battery capacity / Ah")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    return path.name


def _html(
    study: dict[str, Any],
    ok: pd.DataFrame,
    failed: pd.DataFrame,
    front: pd.DataFrame,
    figures: list[str],
) -> str:
    shown = ["cycle", "strategy", *[c for c in ok.columns if c.startswith("param:")], FUEL,
             "fuel_g", "delta_soc", "nox_g", "soot_g", "mean_speed_rpm", "stalled"]  # fmt: skip
    shown = [c for c in shown if c in ok.columns]
    on_front = set(front["run_id"]) if "run_id" in front else set()
    head = "".join(f"<th>{html.escape(c)}</th>" for c in ["front", *shown])
    body = "\n".join(
        "<tr><td>" + ("★" if r.get("run_id") in on_front else "") + "</td>"
        + "".join(f"<td>{html.escape(_fmt(r.get(c)))}</td>" for c in shown) + "</tr>"
        for r in ok.sort_values(["cycle", FUEL]).to_dict(orient="records")
    )  # fmt: skip
    errors = "".join(
        f"<li>{html.escape(str(r['strategy']))} on {html.escape(str(r['cycle']))}: "
        f"{html.escape(str(r['error']))}</li>"
        for r in failed.to_dict(orient="records")
    )
    images = "\n".join(f'<img src="{f}" alt="{f}">' for f in figures)
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>nrmm study</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}}
.wide{{overflow-x:auto}} td,th{{padding:2px 8px;text-align:right;white-space:nowrap}}
img{{max-width:100%}}</style></head><body>
<h1>nrmm study: {html.escape(str(study.get("source", "")))}</h1>
<p>{len(ok)} finished run(s), {len(failed)} failed. Fuel at equal SoC: fuel − λ·ΔSoC with
λ = {study.get("soc_value_g")} g per unit SoC. ★: on the Pareto front of its cycle (fuel,
NOx, soot; stalled runs excluded).</p>
{images}
<div class="wide"><table><tr>{head}</tr>
{body}</table></div>
{"<h2>Failed runs</h2><ul>" + errors + "</ul>" if errors else ""}
</body></html>
"""


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
