"""Results of a closed-loop run: the table, its summary, and averages over repetitions.

Summary quantities (SI; ``mean_speed_rpm`` and the litres for people):

* ``fuel_g, fuel_l, co_g, hc_g, nox_g, soot_g``: integrals of the mass-flow columns;
* ``mean_speed_rad_s`` (and ``_rpm``), ``mean_load_power_W``, ``engine_work_J``, ``isg_work_J``;
* ``delta_soc`` (NaN without battery);
* ``eec_share``: electrical energy conversion share, ``∫|T_isg ω| dt / ∫(|T_ice ω| + |T_isg ω|) dt``
  (the "rate of electrical and overall energy conversion" of section 5.2.3);
* ``stalled``, ``stall_time_s``;
* time outside limits: speed below/above the hybrid range (Table 5.1), SoC, current, voltage;
* faults and fallbacks (from the ``step_flags``, ``fallback_level`` and ``faults_injected``
  columns; counts of 10 ms steps): ``fault_steps`` (any injected fault),
  ``injected_steps_<kind>`` per kind of :data:`nrmm.simulation.faults.FAULT_KINDS`,
  ``flagged_steps_<flag>`` per :class:`nrmm.control.flags.StepFlag`,
  ``fallback_steps_shifted_plan``, ``_rule``, ``_safe_torque``; ``nonfinite_setpoints``
  (set-points applied to the plant that are not finite: 0, the runner refuses them);
  time at a limit: ``time_setpoint_clipped_s``
  (a set-point clipped by the plant), ``time_battery_power_limited_s`` (a battery power request
  beyond the pack's V0²/4R, or a charge beyond its voltage limit), ``time_at_limit_s`` (either);
* ``wall_clock_s``, ``realtime_factor`` (simulated time / wall-clock time);
* from controllers that have ``controller_stats()`` (e.g. ``hybrid-rule``): step-time statistics
  ``controller_step_ms_p50/_p99/_max``, ``slave_step_ms_p50/_p99/_max``, ``fallback_count``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from nrmm.control.flags import FALLBACK_LEVELS, StepFlag
from nrmm.powertrain.parameters import PowertrainConfig
from nrmm.simulation.faults import FAULT_KINDS

__all__ = [
    "COUNT_KEYS",
    "SimulationResult",
    "combine_repetitions",
    "fault_counts",
    "summarize",
    "summarize_repetitions",
]

_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
# step counts: summed over the repetitions (totals of the run), not averaged
COUNT_KEYS = (
    "fault_steps",
    "nonfinite_setpoints",
    *(f"injected_steps_{k}" for k in FAULT_KINDS),
    *(f"flagged_steps_{str(f.name).lower()}" for f in StepFlag),
    *(f"fallback_steps_{n.replace(' ', '_')}" for n in FALLBACK_LEVELS[1:]),
)


def fault_counts(table: pd.DataFrame, dt_s: float) -> dict[str, Any]:
    """Fault, flag and fallback counts and time at a limit of a results table."""
    n = len(table)
    zeros = np.zeros(n, dtype=np.int64)
    flags = table["step_flags"].to_numpy() if "step_flags" in table else zeros
    level = table["fallback_level"].to_numpy() if "fallback_level" in table else zeros
    injected = table["faults_injected"].to_numpy() if "faults_injected" in table else zeros
    out: dict[str, Any] = {"fault_steps": int(np.count_nonzero(injected))}
    for i, kind in enumerate(FAULT_KINDS):
        out[f"injected_steps_{kind}"] = int(np.count_nonzero(injected & (1 << i)))
    for flag in StepFlag:
        out[f"flagged_steps_{str(flag.name).lower()}"] = int(np.count_nonzero(flags & flag))
    for value, name in enumerate(FALLBACK_LEVELS[1:], start=1):
        out[f"fallback_steps_{name.replace(' ', '_')}"] = int(np.count_nonzero(level == value))
    applied = table[["torque_ice_set_Nm", "torque_isg_set_Nm"]].to_numpy()
    out["nonfinite_setpoints"] = int(np.count_nonzero(~np.isfinite(applied)))
    clipped = (flags & StepFlag.SETPOINT_CLIPPED) != 0
    limited = (flags & StepFlag.BATTERY_POWER_LIMITED) != 0
    out["time_setpoint_clipped_s"] = float(np.count_nonzero(clipped) * dt_s)
    out["time_battery_power_limited_s"] = float(np.count_nonzero(limited) * dt_s)
    out["time_at_limit_s"] = float(np.count_nonzero(clipped | limited) * dt_s)
    return out


def summarize(table: pd.DataFrame, dt_s: float, config: PowertrainConfig) -> dict[str, Any]:
    """Summary of one run (or one repetition) from its results table."""
    w = table["speed_rad_s"].to_numpy()
    p_ice = table["torque_ice_Nm"].to_numpy() * w
    p_isg = table["torque_isg_Nm"].to_numpy() * w
    stalled = table["stalled"].to_numpy()
    soc = table["soc"].to_numpy()
    current = table["current_A"].to_numpy()
    voltage = table["voltage_V"].to_numpy()
    b, s = config.battery, config.shaft
    running = ~stalled
    fuel_g = float(np.sum(table["fuel_g_s"].to_numpy()) * dt_s)
    total_conversion = float(np.sum(np.abs(p_ice) + np.abs(p_isg)) * dt_s)
    has_battery = bool(np.any(np.isfinite(soc)))
    summary: dict[str, Any] = {
        "duration_s": len(table) * dt_s,
        "fuel_g": fuel_g,
        "fuel_l": fuel_g / config.engine.fuel_density_g_l,
        "co_g": float(np.sum(table["co_g_s"].to_numpy()) * dt_s),
        "hc_g": float(np.sum(table["hc_g_s"].to_numpy()) * dt_s),
        "nox_g": float(np.sum(table["nox_g_s"].to_numpy()) * dt_s),
        "soot_g": float(np.sum(table["soot_g_s"].to_numpy()) * dt_s),
        "mean_speed_rad_s": float(np.mean(w)),
        "mean_speed_rpm": float(np.mean(w)) * _RAD_S_TO_RPM,
        "mean_load_power_W": float(np.mean(table["load_power_W"].to_numpy())),
        "engine_work_J": float(np.sum(p_ice) * dt_s),
        "isg_work_J": float(np.sum(p_isg) * dt_s),
        "delta_soc": float(soc[-1] - soc[0]) if has_battery else math.nan,
        "eec_share": float(np.sum(np.abs(p_isg)) * dt_s / total_conversion)
        if total_conversion > 0
        else 0.0,
        "stalled": bool(np.any(stalled)),
        "stall_time_s": float(table["time_s"].to_numpy()[np.argmax(stalled)])
        if np.any(stalled)
        else math.nan,
        "time_speed_below_min_s": float(np.sum(running & (w < s.speed_min_rad_s)) * dt_s),
        "time_speed_above_max_s": float(np.sum(running & (w > s.speed_max_rad_s)) * dt_s),
        "time_soc_outside_s": float(np.sum((soc < b.soc_min) | (soc > b.soc_max)) * dt_s),
        "time_current_outside_s": float(
            np.sum((current < b.current_min_A) | (current > b.current_max_A)) * dt_s
        ),
        "time_voltage_outside_s": float(
            np.sum((voltage < b.voltage_min_V) | (voltage > b.voltage_max_V)) * dt_s
        ),
        "soc_start": float(soc[0]) if has_battery else math.nan,
        "soc_end": float(soc[-1]) if has_battery else math.nan,
    }
    summary.update(fault_counts(table, dt_s))
    return summary


def summarize_repetitions(
    table: pd.DataFrame, dt_s: float, config: PowertrainConfig
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Per-repetition summaries and their average (the dissertation's 10x repetition)."""
    rows = []
    for _, part in table.groupby("repetition", sort=True):
        row = summarize(part, dt_s, config)
        row["repetition"] = int(part["repetition"].iloc[0])
        rows.append(row)
    per = pd.DataFrame(rows)
    return per, combine_repetitions(per)


def combine_repetitions(per: pd.DataFrame) -> dict[str, Any]:
    """The run's summary from its per-repetition summaries: quantities averaged (per cycle),
    step counts (:data:`COUNT_KEYS`) and times at a limit summed, the first stall kept."""
    mean: dict[str, Any] = {}
    for key in per.columns:
        if key in ("repetition", "stalled", "stall_time_s", "soc_start", "soc_end"):
            continue
        if key in COUNT_KEYS:
            mean[key] = int(per[key].sum())
        else:
            mean[key] = float(per[key].mean())
    for key in ("time_setpoint_clipped_s", "time_battery_power_limited_s", "time_at_limit_s"):
        if key in per:
            mean[key] = float(per[key].sum())
    mean["stalled"] = bool(per["stalled"].any())
    stall_times = per["stall_time_s"].dropna()
    mean["stall_time_s"] = float(stall_times.iloc[0]) if len(stall_times) else math.nan
    mean["n_repetitions"] = len(per)
    return mean


@dataclass
class SimulationResult:
    """A closed-loop run.

    Attributes
    ----------
    table : DataFrame
        One row per 10 ms step (values at the start of the step).
    summary : dict
        Averages over the repetitions of the cycle (:func:`summarize_repetitions`), plus
        ``strategy``, ``wall_clock_s``, ``realtime_factor``, ``total_delta_soc``.
    per_repetition : DataFrame
        The summary of every repetition.
    final_speed_rad_s : float
        Shaft speed after the last step (for energy balances).
    """

    table: pd.DataFrame
    summary: dict[str, Any]
    per_repetition: pd.DataFrame = field(default_factory=pd.DataFrame)
    final_speed_rad_s: float = math.nan

    def to_frame(self) -> pd.DataFrame:
        """The results table."""
        return self.table
