"""The fixed-step 10 ms closed loop: duty cycle -> strategy -> plant, then emissions in one pass.

Per step k the strategy sees the plant's state at k and the cycle's row k, returns set-points, and
the plant advances to k+1. After the loop, fuel and emission flows are evaluated on the whole
trajectory at once (vectorised maps, soot with the torque gradient). A cycle repeated n times
runs back to back with the states carried over (the dissertation averages 10 repetitions so that
SoC effects cancel); the summary averages the repetitions.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from nrmm.control.base import CycleInput, Observation, Strategy
from nrmm.cycles.schema import validate_duty_cycle
from nrmm.powertrain.plants import ConventionalPlant, ParallelHybridPlant
from nrmm.simulation.results import SimulationResult, summarize_repetitions

if TYPE_CHECKING:
    from nrmm.simulation.bms import OnboardBms

__all__ = ["repeat_cycle", "simulate"]

_COLUMNS = (
    "speed_rad_s",
    "torque_ice_Nm",
    "torque_isg_Nm",
    "torque_ice_set_Nm",
    "torque_isg_set_Nm",
    "soc",
    "current_A",
    "voltage_V",
    "battery_degC",
    "isg_degC",
    "stalled",
)


def repeat_cycle(cycle: pd.DataFrame, n_repeats: int, dt_s: float = 0.01) -> pd.DataFrame:
    """The cycle ``n_repeats`` times back to back, time continuing, with a ``repetition`` column."""
    if not (isinstance(n_repeats, int) and n_repeats >= 1):
        raise ValueError(f"n_repeats: expected an integer >= 1, got {n_repeats!r}")
    n = len(cycle)
    out = pd.concat([cycle] * n_repeats, ignore_index=True)
    out["time_s"] = np.arange(n * n_repeats) * dt_s
    out["repetition"] = np.repeat(np.arange(n_repeats), n)
    return out


def _column(table: pd.DataFrame, name: str) -> list[float]:
    if name in table.columns:
        return table[name].to_numpy(dtype=float).tolist()
    return [math.nan] * len(table)


def simulate(
    cycle: pd.DataFrame,
    strategy: Strategy,
    plant: ConventionalPlant | ParallelHybridPlant | None = None,
    n_repeats: int = 1,
    progress: bool = False,
    soot_transient_gain: float | None = None,
    bms: OnboardBms | None = None,
) -> SimulationResult:
    """Run ``strategy`` on ``plant`` over a duty cycle (repeated ``n_repeats`` times).

    Parameters
    ----------
    cycle : DataFrame
        Duty-cycle table at the plant's ``dt_s`` (validated here).
    strategy : Strategy
        The energy manager (e.g. :class:`nrmm.simulation.ConventionalStrategy`).
    plant : ConventionalPlant or ParallelHybridPlant, optional
        Default: a :class:`ConventionalPlant` on the shipped configuration.
    n_repeats : int
        Back-to-back repetitions; the summary averages them.
    progress : bool
        Show a progress bar on standard error.
    soot_transient_gain : float, optional
        k_tr for the soot post-processing; default the engine parameter.
    bms : OnboardBms, optional
        An onboard BMS (:func:`nrmm.simulation.bms.make_bms`): the strategy then sees its SoC
        estimate and measured signals instead of the plant's truth; the table gains the
        estimate and the readings, the summary the estimation error. Default: the true SoC.

    Returns
    -------
    SimulationResult
    """
    if not isinstance(strategy, Strategy):
        raise TypeError(f"strategy: expected a Strategy, got {type(strategy).__name__}")
    plant = plant if plant is not None else ConventionalPlant()
    dt = plant.dt_s
    table = validate_duty_cycle(cycle, source="cycle", dt_s=dt)
    table = table.drop(columns=[c for c in ("cycle_type", "cycle_index") if c in table.columns])
    table = repeat_cycle(table, n_repeats, dt)
    times = table["time_s"].to_numpy().tolist()
    load = table["load_power_W"].to_numpy().tolist()
    acc = _column(table, "accelerator")
    vel = _column(table, "driving_speed_m_s")
    n = len(times)
    start = time.perf_counter()
    state = plant.initial_state(
        strategy.reset(plant, CycleInput(times[0], load[0], acc[0], vel[0]))
    )
    if bms is not None:
        bms.reset(state.soc)
    observe = bms.observe if bms is not None else None
    current = 0.0
    rows: list[tuple[Any, ...]] = []
    append = rows.append
    step_plant, step_strategy = plant.step, strategy.step
    iterator = tqdm(
        range(n), disable=not progress, file=sys.stderr, unit="step", mininterval=0.5, leave=False
    )
    for k in iterator:
        w, t_ice, t_isg, soc, b_deg, g_deg, v, stalled = state
        obs = Observation(
            times[k], w, t_ice, t_isg, load[k], acc[k], vel[k], soc, v, current, b_deg, g_deg
        )
        if observe is not None:  # the EMS sees what the BMS measures and estimates
            obs = observe(obs)
        t_ice_set, t_isg_set = step_strategy(obs)
        state, current, v_k, ti_app, tg_app = step_plant(state, t_ice_set, t_isg_set, load[k])
        append((w, t_ice, t_isg, ti_app, tg_app, soc, current, v_k, b_deg, g_deg, stalled))
    data = np.array(rows, dtype=float)
    out = pd.DataFrame(data, columns=list(_COLUMNS))
    out["stalled"] = out["stalled"].astype(bool)
    out.insert(0, "time_s", table["time_s"].to_numpy())
    out.insert(4, "load_power_W", table["load_power_W"].to_numpy())
    out.insert(
        5, "accelerator", table["accelerator"].to_numpy() if "accelerator" in table else np.nan
    )
    rates = _emission_rates(plant, out, dt, soot_transient_gain)
    for name, values in rates.items():
        out[name] = values
    out["repetition"] = table["repetition"].to_numpy()
    if bms is not None:
        for name, values in bms.columns().items():
            out[name] = values
    wall = time.perf_counter() - start
    per, summary = summarize_repetitions(out, dt, plant.config)
    summary["strategy"] = getattr(strategy, "name", type(strategy).__name__)
    summary["total_delta_soc"] = (
        float(out["soc"].iloc[-1] - out["soc"].iloc[0]) if plant.has_battery else math.nan
    )
    if bms is not None:
        summary.update(bms.error_summary(out["soc"].to_numpy()))
    summary["wall_clock_s"] = wall
    summary["realtime_factor"] = n * dt / wall if wall > 0 else math.inf
    stats = getattr(strategy, "controller_stats", None)
    if callable(stats):  # controllers report step times (ms) and fallback moves
        summary.update(stats())
    return SimulationResult(out, summary, per, final_speed_rad_s=state.speed_rad_s)


def _emission_rates(
    plant: ConventionalPlant | ParallelHybridPlant,
    table: pd.DataFrame,
    dt_s: float,
    soot_transient_gain: float | None,
) -> dict[str, np.ndarray]:
    """Fuel and emission flows over the whole run in one vectorised pass (zero when stalled)."""
    torque = table["torque_ice_Nm"].to_numpy()
    rate = np.diff(torque, prepend=torque[0]) / dt_s
    rates = plant.engine.emission_rates(
        table["speed_rad_s"].to_numpy(), torque, rate, soot_transient_gain
    )
    running = ~table["stalled"].to_numpy()
    return {name: np.where(running, values, 0.0) for name, values in rates.items()}
