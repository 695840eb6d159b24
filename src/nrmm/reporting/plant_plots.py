"""Plant plots: engine operating points on the BSFC map (Fig. 5.2 style).

matplotlib is imported inside the function, so importing this module stays cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["plot_bsfc_operating_points"]

_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


def plot_bsfc_operating_points(
    engine: Any,
    runs: Mapping[str, pd.DataFrame],
    path: str | Path | None = None,
    max_points: int = 4000,
    title: str = "Engine operating points on the BSFC map",
) -> Any:
    """Scatter the engine's operating points of one or more runs over its BSFC map.

    Parameters
    ----------
    engine : nrmm.powertrain.Engine
        Supplies the map, the full-load curve and the power limit.
    runs : mapping of label -> results table
        Tables with ``speed_rad_s`` and ``torque_ice_Nm`` (stalled rows are left out).
    path : str or Path, optional
        Write the figure there (format from the suffix).
    max_points : int
        Points per run after even thinning (keeps files small).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    lo, hi = engine.speed_range_rad_s
    w = np.linspace(lo, hi, 120)
    t_max = engine.max_torque_Nm(w)
    tt = np.linspace(1.0, float(t_max.max()), 100)
    ww, grid_t = np.meshgrid(w, tt)
    bsfc = engine.bsfc_g_kWh(ww, grid_t)
    bsfc = np.where(grid_t <= engine.max_torque_Nm(ww), bsfc, np.nan)
    fig = Figure(figsize=(8.0, 5.5), layout="constrained")
    ax = fig.add_subplot()
    levels = [195, 200, 205, 210, 215, 220, 230, 240, 260, 280, 320, 400]
    contour = ax.contour(
        ww * _RAD_S_TO_RPM, grid_t, bsfc, levels=levels, colors="0.55", linewidths=0.8
    )
    ax.clabel(contour, fmt="%d", fontsize=7)
    ax.plot(w * _RAD_S_TO_RPM, t_max, "k-", lw=1.5, label="full load (215 kW limit)")
    ax.plot(w * _RAD_S_TO_RPM, engine.min_torque_Nm(w), "k--", lw=1.0, label="motoring")
    markers = ["x", "o", "s", "^", "d"]
    for i, (label, table) in enumerate(runs.items()):
        running = table[~table["stalled"]] if "stalled" in table.columns else table
        step = max(1, len(running) // max_points)
        part = running.iloc[::step]
        ax.scatter(
            part["speed_rad_s"] * _RAD_S_TO_RPM,
            part["torque_ice_Nm"],
            s=6,
            marker=markers[i % len(markers)],
            alpha=0.5,
            label=label,
        )
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N·m]")
    ax.set_title(title + " (contours: BSFC in g/kWh)")
    ax.axhline(0.0, color="0.8", lw=0.6)
    ax.legend(loc="lower right", fontsize=8)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=130)
    return fig
