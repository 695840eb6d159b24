"""Battery model plots: measured vs simulated voltage, lookup tables (Fig. 2.8 style).

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_lookup_tables", "plot_validation"]


def plot_validation(
    traces: Sequence[Mapping[str, Any]], path: str | Path | None = None, max_points: int = 20000
) -> Any:
    """One panel pair per trace: measured and simulated voltage, and the error in mV.

    Each trace is a mapping with ``name, time_s, measured_V, simulated_V`` (arrays).
    Returns the :class:`matplotlib.figure.Figure` (written to ``path`` if given).
    """
    from matplotlib.figure import Figure

    if not traces:
        raise ValueError("plot_validation: expected at least one trace, got none")
    fig = Figure(figsize=(10, 3.2 * len(traces)), layout="constrained")
    axes = fig.subplots(2 * len(traces), 1, squeeze=False, height_ratios=[2, 1] * len(traces))
    for n, trace in enumerate(traces):
        t = np.asarray(trace["time_s"], float) / 3600.0
        y, y_hat = np.asarray(trace["measured_V"], float), np.asarray(trace["simulated_V"], float)
        step = max(1, t.size // max_points)
        ax_v, ax_e = axes[2 * n, 0], axes[2 * n + 1, 0]
        ax_v.plot(t[::step], y[::step], lw=0.6, label="measured")
        ax_v.plot(t[::step], y_hat[::step], lw=0.6, label="simulated (free run)")
        ax_v.set_ylabel("voltage / V")
        ax_v.set_title(str(trace["name"]))
        ax_v.legend(loc="lower left", fontsize=8)
        ax_e.plot(t[::step], 1e3 * (y_hat - y)[::step], lw=0.5, color="C3")
        ax_e.set_ylabel("error / mV")
        ax_e.set_xlabel("time / h")
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def plot_lookup_tables(
    tables: Mapping[str, Any],
    path: str | Path | None = None,
    reference_ocv: Mapping[str, Any] | None = None,
) -> Any:
    """R_int over SoC per temperature (discharge branch) and V0 over SoC (Fig. 2.8 style).

    ``tables`` is :func:`nrmm.battery.models.interpret.lookup_tables` output; ``reference_ocv``
    optionally ``{"soc": [...], "ocv_V": {temperature: [...]}}`` drawn dashed.
    """
    from matplotlib.figure import Figure

    soc = np.asarray(tables["soc"], float)
    temps = np.asarray(tables["temperature_degC"], float)
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax_r, ax_v = fig.subplots(1, 2)
    r_dis = np.asarray(tables["r_int_discharge_ohm"], float)
    v0 = np.asarray(tables["v0_V"], float)
    for j, temp in enumerate(temps):
        ax_r.plot(soc, 1e3 * r_dis[:, j], label=f"{temp:.1f} °C", color=f"C{j}")
        ax_v.plot(soc, v0[:, j], label=f"{temp:.1f} °C", color=f"C{j}")
    if reference_ocv is not None:
        ref_soc = np.asarray(reference_ocv["soc"], float)
        for j, (temp, ocv) in enumerate(reference_ocv["ocv_V"].items()):
            ax_v.plot(ref_soc, ocv, ls="--", color=f"C{j}", lw=0.8, label=f"true OCV {temp}")
    ax_r.set_xlabel("SoC")
    ax_r.set_ylabel("R_int (discharge) / mΩ")
    ax_v.set_xlabel("SoC")
    ax_v.set_ylabel("V0 / V")
    ax_r.legend(fontsize=8)
    ax_v.legend(fontsize=8)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
