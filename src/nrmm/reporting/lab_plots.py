"""Plots of measurement tables: voltage, current, temperature and SoC over time.

matplotlib is imported inside the function, so importing this module stays cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["plot_measurement"]


def plot_measurement(
    table: pd.DataFrame, path: str | Path | None = None, title: str = "Measurement"
) -> Any:
    """Four stacked panels (voltage, current, temperatures, SoC) of a measurement table.

    Parameters
    ----------
    table
        A measurement table (``soc`` and ``ambient_degC`` drawn where present).
    path
        Write the figure there (format from the suffix).
    title
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    t = table["time_s"].to_numpy(float)
    panels = 4 if "soc" in table.columns else 3
    fig = Figure(figsize=(9.0, 2.0 * panels + 0.6), layout="constrained")
    axes = fig.subplots(panels, 1, sharex=True)
    axes[0].plot(t, table["voltage_V"], lw=0.7, color="C0")
    axes[0].set_ylabel("voltage (V)")
    axes[1].plot(t, table["current_A"], lw=0.7, color="C1")
    axes[1].axhline(0.0, color="0.6", lw=0.5)
    axes[1].set_ylabel("current (A)\n+ charges")
    axes[2].plot(t, table["temperature_degC"], lw=0.9, color="C3", label="cell")
    if "ambient_degC" in table.columns:
        axes[2].plot(t, table["ambient_degC"], lw=0.9, color="0.4", ls="--", label="chamber")
    axes[2].set_ylabel("temperature (°C)")
    axes[2].legend(loc="best", fontsize=8)
    if panels == 4:
        axes[3].plot(t, 100.0 * table["soc"], lw=0.9, color="C2")
        capacity = table.attrs.get("capacity_Ah")
        axes[3].set_ylabel("SoC (%)" + (f"\n{capacity:.3f} Ah" if capacity else ""))
    axes[-1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
