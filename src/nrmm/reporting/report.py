"""``nrmm report``: results folders of ``nrmm simulate`` -> one HTML report comparing them.

Each folder holds ``summary.json`` (required) and ``results.parquet`` (the 10 ms trajectory;
without it the folder appears in the table but not in the plots). The first folder is the
baseline: fuel and emissions of the others are given as absolute values and as the change
against it. Fuel is reported as measured, beside the battery's SoC change, not corrected for it:
a correction needs an assumption (the cost of the charge), which the reader should see and
choose (``experiments/exp_slave.py`` and the like state theirs).

A run whose engine stalled is a failed run: its fuel and emissions stop at the stall, so they
are never shown as a change against the baseline (the change columns read "stalled" and are
NaN in ``comparison.csv``); a stalled baseline makes every change undefined.

The report folder gets ``index.html``, ``comparison.csv``, ``summary.json`` and the PNG figures
(time series of speed, torques and SoC; engine operating points on the BSFC map).
"""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from nrmm.signals.io import atomic_file, atomic_write_csv, atomic_write_text

__all__ = ["COMPARED", "ResultFolder", "build_report", "compare", "read_result_folder"]

# summary fields shown per run; the first six also as change against the baseline
COMPARED = ("fuel_g", "fuel_l", "soot_g", "nox_g", "co_g", "hc_g")
_SHOWN = (
    "strategy",
    "cycle",
    "n_repeats",
    *COMPARED,
    "delta_soc",
    "mean_speed_rpm",
    "stalled",
    "stall_time_s",
)
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class ResultFolder:
    """One run: its label, its summary and (if present) its trajectory table."""

    label: str
    summary: dict[str, Any]
    table: pd.DataFrame | None


def read_result_folder(folder: str | os.PathLike[str], label: str | None = None) -> ResultFolder:
    """Read ``summary.json`` and, if present, ``results.parquet`` of one ``nrmm simulate`` run."""
    path = Path(folder)
    summary_path = path / "summary.json"
    if not summary_path.is_file():
        raise ValueError(f"{summary_path}: missing (expected the output folder of nrmm simulate)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(
            f"{summary_path}: not valid JSON ({err}); expected nrmm simulate's"
        ) from None
    if not isinstance(summary, dict):
        raise ValueError(f"{summary_path}: expected a JSON object, got {type(summary).__name__}")
    missing = [k for k in COMPARED if not isinstance(summary.get(k), int | float)]
    if missing:
        raise ValueError(f"{summary_path}: fields {missing} missing or not numbers")
    table_path = path / "results.parquet"
    try:
        table = pd.read_parquet(table_path) if table_path.is_file() else None
    except (OSError, ValueError) as err:
        detail = " ".join(str(err).split())
        raise ValueError(f"{table_path}: cannot be read as Parquet ({detail})") from None
    if table is not None and not {"time_s", "speed_rad_s", "soc"} <= set(table.columns):
        raise ValueError(f"{table_path}: expected columns time_s, speed_rad_s, soc")
    return ResultFolder(label or path.name, summary, table)


def compare(runs: Sequence[ResultFolder]) -> pd.DataFrame:
    """One row per run: the shown summary fields and ``<field>_change`` (fraction) against the
    first run for the fields of :data:`COMPARED`."""
    if not runs:
        raise ValueError("compare: expected at least one results folder")
    base = runs[0].summary
    base_stalled = bool(base.get("stalled"))
    rows = []
    for run in runs:
        row: dict[str, Any] = {"label": run.label}
        row.update({k: run.summary.get(k) for k in _SHOWN})
        row["stalled"] = bool(run.summary.get("stalled"))
        comparable = not (row["stalled"] or base_stalled)
        for k in COMPARED:
            ref = float(base[k])
            change = float(run.summary[k]) / ref - 1.0 if ref != 0 and comparable else math.nan
            row[f"{k}_change"] = change
        rows.append(row)
    return pd.DataFrame(rows)


def build_report(
    folders: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    config: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Write the report of ``folders`` (the first is the baseline) into ``out``; return its
    summary (also written as ``summary.json``). ``config``: the powertrain TOML the runs used
    (its engine draws the BSFC map; default Table 5.1)."""
    if labels is not None and len(labels) != len(folders):
        raise ValueError(f"labels: expected {len(folders)} (one per folder), got {len(labels)}")
    names = labels if labels is not None else [None] * len(folders)
    runs = [read_result_folder(f, n) for f, n in zip(folders, names, strict=True)]
    if len({r.label for r in runs}) != len(runs):
        raise ValueError(f"labels: expected distinct labels, got {[r.label for r in runs]}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    table = compare(runs)
    atomic_write_csv(table, folder / "comparison.csv")
    figures = _figures(runs, folder, config)
    summary = {
        "report": str(folder / "index.html"),
        "baseline": runs[0].label,
        "runs": json.loads(table.to_json(orient="records")),
        "figures": figures,
        "without_trajectory": [r.label for r in runs if r.table is None],
        "stalled": [r.label for r in runs if r.summary.get("stalled")],
    }
    atomic_write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", folder / "summary.json")
    atomic_write_text(_html(table, figures, runs[0].label), folder / "index.html")
    return summary


def _figures(
    runs: Sequence[ResultFolder], folder: Path, config: str | os.PathLike[str] | None
) -> list[str]:
    with_table = {r.label: r.table for r in runs if r.table is not None}
    if not with_table:
        return []
    from nrmm.powertrain import Engine, load_powertrain_config
    from nrmm.reporting.plant_plots import plot_bsfc_operating_points

    _plot_time_series(with_table, folder / "time_series.png")
    engine = Engine(load_powertrain_config(None if config is None else Path(config)).engine)
    plot_bsfc_operating_points(engine, with_table, folder / "bsfc.png")
    return ["time_series.png", "bsfc.png"]


def _plot_time_series(tables: dict[str, pd.DataFrame], path: Path, max_points: int = 20000) -> Any:
    from matplotlib.figure import Figure

    panels = (
        ("speed_rad_s", "speed / rpm", _RAD_S_TO_RPM),
        ("torque_ice_Nm", "ICE torque / N·m", 1.0),
        ("torque_isg_Nm", "ISG torque / N·m", 1.0),
        ("soc", "SoC", 1.0),
    )
    fig = Figure(figsize=(10, 8), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True)
    for label, table in tables.items():
        step = max(1, len(table) // max_points)
        t = table["time_s"].to_numpy(float)[::step]
        for ax, (column, _, scale) in zip(axes, panels, strict=True):
            if column in table.columns:
                ax.plot(t, scale * table[column].to_numpy(float)[::step], lw=0.7, label=label)
    for ax, (_, ylabel, _) in zip(axes, panels, strict=True):
        ax.set_ylabel(ylabel)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[-1].set_xlabel("time / s")
    with atomic_file(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return fig


def _html(table: pd.DataFrame, figures: list[str], baseline: str) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in table.columns)
    body = "\n".join(
        ('<tr class="stalled">' if row.get("stalled") else "<tr>")
        + "".join(
            f"<td>{html.escape(_fmt(str(c), v, bool(row.get('stalled'))))}</td>"
            for c, v in row.items()
        )
        + "</tr>"
        for row in table.to_dict(orient="records")
    )
    stalled = [str(r["label"]) for r in table.to_dict(orient="records") if r.get("stalled")]
    warning = (
        f'<p class="stalled"><b>Stalled: {html.escape(", ".join(stalled))}.</b> The engine '
        "died during these runs; their fuel and emissions stop at the stall and are not "
        "savings, so no change is given for them.</p>"
        if stalled
        else ""
    )
    images = "\n".join(f'<img src="{f}" alt="{f}">' for f in figures)
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>nrmm report</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}
td,th{{padding:2px 8px;text-align:right}} img{{max-width:100%}}
.stalled{{color:#a00;background:#fee}}</style></head><body>
<h1>nrmm report</h1>
<p>Baseline: {html.escape(baseline)}. Per cycle, averaged over the repetitions; <i>_change</i>
is the change against the baseline. Fuel as measured, beside the SoC change (not corrected).</p>
{warning}
<table><tr>{head}</tr>
{body}</table>
{images}
</body></html>
"""


def _fmt(column: str, value: Any, stalled: bool = False) -> str:
    if stalled and column.endswith("_change"):
        return "stalled"
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if column.endswith("_change"):
        return f"{100 * value:+.1f} %"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
