"""Plots of the slave MPC experiments (Fig. 5.3, Fig. 4.4 ideas) and the load prediction.

matplotlib is imported inside the functions, so importing this module stays cheap. Every
function takes the plain data the experiment stores (``experiments/exp_slave.py``) and a path.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "plot_convergence",
    "plot_load_prediction_rmse",
    "plot_min_speed_distribution",
    "plot_peak_event",
]


def _figure(n_rows: int, n_cols: int, size: tuple[float, float]) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(n_rows, n_cols, figsize=size, squeeze=False)


def _save(fig: Any, path: str | Path | None) -> Any:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return fig


def plot_peak_event(typical: Mapping[str, Any], path: str | Path | None = None) -> Any:
    """Fig. 5.3 style: speed (and demand), ICE torque, ISG torque, load; prediction off vs on.

    ``typical`` maps a scenario name to ``{"event", "off", "on"}`` time-series dicts.
    """
    names = list(typical)
    fig, axes = _figure(4, len(names), (6.0 * len(names), 9.0))
    for j, name in enumerate(names):
        for key, style in (("off", "-"), ("on", "--")):
            s = typical[name][key]
            t = np.asarray(s["time_s"])
            label = "LP " + key
            axes[0, j].plot(t, s["speed_rpm"], style, label=f"ω, {label}")
            axes[0, j].plot(t, s["speed_demand_rpm"], style, alpha=0.5, label=f"ω_dmd, {label}")
            axes[1, j].plot(t, s["torque_ice_Nm"], style, label=label)
            axes[2, j].plot(t, s["torque_isg_Nm"], style, label=label)
            axes[3, j].plot(t, s["load_kW"], style, label=label)
        axes[0, j].axhline(1000.0, color="k", lw=0.6)
        axes[0, j].set_title(f"{name}: event seed {typical[name]['event']}")
        for i, ylabel in enumerate(("speed rpm", "T_ice N·m", "T_isg N·m", "P_load kW")):
            axes[i, j].set_ylabel(ylabel)
            axes[i, j].grid(alpha=0.3)
        axes[0, j].legend(fontsize=7)
        axes[3, j].set_xlabel("time s")
    fig.tight_layout()
    return _save(fig, path)


def plot_min_speed_distribution(events: Mapping[str, Any], path: str | Path | None = None) -> Any:
    """Histogram of the minimum speed per event, prediction off vs on, per scenario."""
    names = list(events)
    fig, axes = _figure(1, len(names), (5.5 * len(names), 3.8))
    for j, name in enumerate(names):
        ax = axes[0, j]
        for key in ("off", "on"):
            mins = [r["min_speed_rpm"] for r in events[name][key]]
            ax.hist(mins, bins=20, alpha=0.55, label=f"LP {key}")
        ax.axvline(1000.0, color="k", lw=0.8)
        ax.set_xlabel("minimum speed in the event rpm")
        ax.set_ylabel("events")
        ax.set_title(name)
        ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def plot_convergence(cases: Mapping[str, Any], path: str | Path | None = None) -> Any:
    """Fig. 4.4 idea: state trajectories (ω, T_ice, T_isg) from inside/outside the window."""
    fig, axes = _figure(1, 3, (15.0, 4.2))
    for name, case in cases.items():
        traj = np.asarray(case["trajectory"])
        t = np.arange(len(traj)) * 0.05
        axes[0, 0].plot(t, traj[:, 0], label=name)
        axes[0, 1].plot(traj[:, 0], traj[:, 1], label=name)
        axes[0, 2].plot(traj[:, 0], traj[:, 2], label=name)
    for ax in axes[0]:
        ax.axvline(104.72, color="k", lw=0.6) if ax is not axes[0, 0] else None
        ax.grid(alpha=0.3)
    axes[0, 0].axhspan(104.72, 209.44, color="g", alpha=0.08)
    axes[0, 0].set_xlabel("time s")
    axes[0, 0].set_ylabel("ω rad/s")
    axes[0, 1].set_xlabel("ω rad/s")
    axes[0, 1].set_ylabel("T_ice N·m")
    axes[0, 2].set_xlabel("ω rad/s")
    axes[0, 2].set_ylabel("T_isg N·m")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_load_prediction_rmse(data: Mapping[str, Any], path: str | Path | None = None) -> Any:
    """RMSE per horizon step: Bayesian predictor variants vs persistence (all, peak onsets)."""
    fig, axes = _figure(1, 2, (11.0, 3.8))
    for key in ("persistence", "max", "mean", "expected"):
        if key not in data:
            continue
        h = np.arange(1, len(data[key]["rmse_W"]) + 1)
        axes[0, 0].plot(h, np.asarray(data[key]["rmse_W"]) / 1e3, label=key)
        axes[0, 1].plot(h, np.asarray(data[key]["rmse_onset_W"]) / 1e3, label=key)
    axes[0, 0].set_title("all samples")
    axes[0, 1].set_title("peak onsets (P(k+25) − P(k) > 40 kW)")
    for ax in axes[0]:
        ax.set_xlabel("horizon step h (10 ms)")
        ax.set_ylabel("RMSE kW")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    return _save(fig, path)
