"""A people-readable summary of a measurement table (what ``nrmm data check`` prints)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from nrmm.signals.timing import sampling_summary

__all__ = ["format_summary", "summarize"]


def summarize(table: pd.DataFrame) -> dict[str, Any]:
    """Duration, sampling, column ranges, charge throughput and SoC span of ``table``."""
    t = table["time_s"].to_numpy(float)
    i = table["current_A"].to_numpy(float)
    charge_As = np.concatenate([[0.0], np.cumsum(i[1:] * np.diff(t))])
    out: dict[str, Any] = {
        "n_samples": len(table),
        "duration_s": float(t[-1] - t[0]),
        **sampling_summary(table),
        "net_charge_Ah": float(charge_As[-1] / 3600.0),
        "discharged_Ah": float(-np.sum(np.minimum(i[1:], 0.0) * np.diff(t)) / 3600.0),
        "ranges": {
            c: [float(table[c].min()), float(table[c].max())]
            for c in table.columns
            if c != "time_s"
        },
    }
    if "soc" in table.columns:
        out["soc_span"] = [float(table["soc"].min()), float(table["soc"].max())]
    for key in ("capacity_Ah", "pauses", "dropped_repeats", "notes", "citation"):
        if key in table.attrs:
            out[key] = table.attrs[key]
    return out


def format_summary(name: str, summary: dict[str, Any]) -> str:
    """The summary as a few aligned lines of text."""
    lines = [
        f"{name}: usable measurement table",
        f"  samples   {summary['n_samples']}, duration {summary['duration_s']:.1f} s",
        f"  sampling  median {summary['dt_median_s']:.4g} s (min {summary['dt_min_s']:.4g}, "
        f"max {summary['dt_max_s']:.4g}){'' if summary['uniform'] else ', non-uniform'}",
        f"  charge    net {summary['net_charge_Ah']:+.4f} Ah, discharged "
        f"{summary['discharged_Ah']:.4f} Ah",
    ]
    for column, (low, high) in summary["ranges"].items():
        lines.append(f"  {column:<17} {low:10.4g} .. {high:10.4g}")
    if "soc_span" in summary:
        capacity = summary.get("capacity_Ah")
        stated = f" (capacity {capacity:g} Ah)" if capacity else ""
        lines.append(
            f"  soc span  {summary['soc_span'][0]:.3f} .. {summary['soc_span'][1]:.3f}{stated}"
        )
    for start, duration in summary.get("pauses", []):
        lines.append(
            f"  pause     {duration / 3600.0:.2f} h at t = {start:.1f} s (hidden logger pause)"
        )
    for note in summary.get("notes", []):
        lines.append(f"  note      {note}")
    if summary.get("dropped_repeats"):
        lines.append(f"  repeats   {summary['dropped_repeats']} repeated time stamp(s) dropped")
    return "\n".join(lines)
