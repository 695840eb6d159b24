"""The machine part of ``nrmm demo``: five energy managers on one reference cycle.

On the shipped wheel loader (or a machine file), ``n_repeats`` passes of the cycle back to back:

* ``conventional``: the ECU governor, engine only;
* ``hybrid-rule``, ``hybrid-mpc`` (cycle-detection forecast), ``ecms``: each with the machine
  file's onboard BMS in the loop (``[bms] soc_source``, the fuzzy observer in the shipped one,
  as ``nrmm simulate``): the strategy sees the estimate from the pack's measured signals, the
  plant keeps the true SoC (``soc_source = "true"``: no BMS);
* ``dp``: the offline optimum on the ECMS run's speed trajectory (:func:`nrmm.control.solve_dp`
  at a coarse step), replayed in the 10 ms loop on the true SoC (an offline plan reads no BMS).

Every run's fuel is also given at equal charge, ``fuel − λ ΔSoC``, with the DP's marginal value
of charge λ (g per unit SoC) and the run's true ΔSoC per cycle; changes are against the
conventional machine, as in Table 5.3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["COMPARED", "HYBRIDS", "run_machine_part"]

HYBRIDS = ("hybrid-rule", "hybrid-mpc", "ecms")
# per-cycle quantities given as change against the conventional machine
COMPARED = ("fuel_g", "fuel_corrected_g", "co_g", "hc_g", "nox_g", "soot_g")
_KEYS = (
    "fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "mean_speed_rpm", "eec_share", "delta_soc",
    "stalled", "realtime_factor",
)  # fmt: skip
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


def run_machine_part(
    folder: Path,
    config: Any,
    cycle_name: str,
    n_repeats: int,
    dp_step_s: float,
    say: Callable[[str], None],
    cycle_seconds: float | None = None,
) -> dict[str, Any]:
    """Run the five strategies into ``folder``; return the comparison and the figure names.

    ``cycle_seconds`` cuts the cycle to its first seconds (shortened runs for tests).
    """
    from nrmm.control import DpGrid, make_strategy
    from nrmm.cycles import reference_cycle
    from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant, load_powertrain_config
    from nrmm.simulation import simulate

    config = load_powertrain_config(None) if config is None else config
    cycle = reference_cycle(cycle_name)
    if cycle_seconds is not None:
        cycle = cycle[cycle["time_s"] < cycle_seconds].reset_index(drop=True)
    results: dict[str, Any] = {}
    say(f"machine: conventional on {cycle_name}, {n_repeats} pass(es) ...")
    results["conventional"] = simulate(
        cycle, make_strategy("conventional"), ConventionalPlant(config), n_repeats
    )
    for name in HYBRIDS:
        say(f"machine: {name} with the BMS ({config.bms.soc_source}) in the loop ...")
        plant = ParallelHybridPlant(config)
        params = {"cycle": cycle, "config": config} if name == "hybrid-mpc" else {}
        results[name] = simulate(
            cycle, make_strategy(name, **params), plant, n_repeats, bms=_bms(config, plant)
        )
    say(f"machine: the offline optimum (DP at {dp_step_s:g} s on the ECMS speed), replayed ...")
    plant = ParallelHybridPlant(config)
    dp = make_strategy(
        "dp", plant=plant, reference_run=results["ecms"], grid=DpGrid(dt_s=dp_step_s)
    )
    results["dp"] = simulate(cycle, dp, plant, n_repeats)
    solution = dp.solution  # type: ignore[attr-defined]
    lam = float(solution.soc_value_g)
    rows = comparison_rows(results, lam)
    figures = _figures(folder, results, plant.engine)
    return {
        "cycle": cycle_name,
        "cycle_duration_s": len(cycle) * config.dt_s,
        "n_repeats": n_repeats,
        "soc_value_g": lam,
        "soc_source": config.bms.soc_source,
        "dp": {
            "step_s": dp_step_s,
            "model_fuel_g_per_cycle": float(solution.fuel_g) / n_repeats,
            "solve_time_s": float(solution.solve_time_s),
        },
        "rows": rows,
        "figures": figures,
    }


def _bms(config: Any, plant: Any) -> Any:
    from nrmm.simulation.bms import make_bms

    return make_bms(config.bms, config.battery, plant.pack_model.cell, config.dt_s)


def comparison_rows(results: dict[str, Any], soc_value_g: float) -> list[dict[str, Any]]:
    """One row per strategy: per-cycle figures, SoC-corrected fuel and changes vs conventional.

    ``fuel_corrected_g = fuel_g − soc_value_g · delta_soc`` (delta_soc: the plant's true SoC
    change per cycle; the conventional machine has no battery and keeps its fuel).
    """
    rows = []
    for name, result in results.items():
        s = result.summary
        row: dict[str, Any] = {"strategy": name, **{k: s[k] for k in _KEYS}}
        row["stalled"] = bool(row["stalled"])
        row["soc_source"] = s.get("soc_source", "true")
        row["soc_estimation_rmse"] = s.get("soc_estimation_rmse")
        delta = row["delta_soc"]
        has_battery = delta is not None and math.isfinite(delta)
        row["delta_soc"] = delta if has_battery else None
        row["fuel_corrected_g"] = s["fuel_g"] - soc_value_g * delta if has_battery else s["fuel_g"]
        rows.append(row)
    base = rows[0]
    for row in rows:
        comparable = not (row["stalled"] or base["stalled"])
        for key in COMPARED:
            ref = float(base[key])
            row[f"{key}_change"] = (
                float(row[key]) / ref - 1.0 if comparable and ref != 0.0 else None
            )
    return rows


def _figures(folder: Path, results: dict[str, Any], engine: Any) -> dict[str, str]:
    from nrmm.reporting.plant_plots import plot_bsfc_operating_points

    plot_bsfc_operating_points(
        engine,
        {"conventional": results["conventional"].table, "hybrid-mpc": results["hybrid-mpc"].table},
        folder / "machine_bsfc.png",
    )
    _plot_time_series({k: r.table for k, r in results.items()}, folder / "machine_time_series.png")
    return {"bsfc": "machine_bsfc.png", "time_series": "machine_time_series.png"}


def _plot_time_series(tables: dict[str, pd.DataFrame], path: Path) -> Any:
    """Speed, ICE and ISG torque, and SoC (true solid, the BMS's estimate dashed) per run."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for n, (label, table) in enumerate(tables.items()):
        color = f"C{n}"
        t = table["time_s"].to_numpy(float)
        axes[0].plot(t, _RAD_S_TO_RPM * table["speed_rad_s"].to_numpy(float), lw=0.7,
                     color=color, label=label)  # fmt: skip
        axes[1].plot(t, table["torque_ice_Nm"].to_numpy(float), lw=0.7, color=color)
        soc = table["soc"].to_numpy(float)
        if np.isfinite(soc).any():
            axes[2].plot(t, table["torque_isg_Nm"].to_numpy(float), lw=0.7, color=color)
            axes[3].plot(t, 100.0 * soc, lw=0.9, color=color)
        if "soc_estimated" in table.columns:
            axes[3].plot(t, 100.0 * table["soc_estimated"].to_numpy(float), lw=0.7, ls="--",
                         color=color)  # fmt: skip
    labels = ("speed / rpm", "ICE torque / N·m", "ISG torque / N·m", "SoC / %")
    for ax, label in zip(axes, labels, strict=True):
        ax.set_ylabel(label)
    axes[0].legend(loc="lower right", fontsize=8, ncol=len(tables))
    axes[3].set_title("SoC: true (solid), the BMS's estimate (dashed)", fontsize=9)
    axes[-1].set_xlabel("time / s")
    fig.savefig(path, dpi=110)
    return fig
