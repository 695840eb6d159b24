"""The offline optimum with the speed as a decision: a relaxation of the plant, a lower bound.

:func:`nrmm.control.strategies.dp.solve_dp` optimises the torque split on the speed trajectory
of a reference run, so a controller that picks another speed can beat it. Here the speed is a
decision too. Per DP step (0.5 s) the control is a pair of levels, the shaft speed ``ω`` and the
ICE torque ``u``, both held over the step; at every 10 ms sample ``j`` of the step the ISG
supplies the rest of the cycle's load, ``T_isg,j = P_load,j / ω − u``. The state is the SoC
alone. What is relaxed, each in the direction of less fuel, so the optimum's model fuel bounds
any run of the plant on the same cycle from below (up to the grids' resolution, whose
convergence ``python experiments/exp_optimum.py`` shows):

* the shaft's inertia: the speed may jump between steps (the kinetic energy a run puts into the
  shaft and takes back is free here; a run pays for it in losses and in speed it cannot reach);
* the ICE and ISG lags and the ICE rate limit (the phlegmatisation): the torque levels may jump;
* the speed floor: ``ω`` at least the driver's minimum (eq. 4.24's ramp from the accelerator,
  :func:`nrmm.control.mpc.constraints.driver_min_speed_rad_s`) at every sample of the step, at
  most the shaft's maximum, as the slave enforces them (softly; a run that dips below them for
  a moment can gain on the bound by that);
* the pack at the cycle's initial temperature, the ISG at its DC voltage there.

Kept: the engine's fuel map and torque limits at ``ω``, the ISG's torque limit and electrical
power map, the pack's ``V_0``/``R`` and current and voltage limits per 0.05 s sub-step, the
coulombic efficiencies and the SoC window; charge sustaining, ``SoC_end = SoC_start``, as an
exact terminal penalty. Everything else is :mod:`nrmm.control.strategies.dp`'s machinery
(the SoC grid, its interpolation, the sub-steps), reused.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from nrmm.control.base import HybridPlant
from nrmm.control.mpc.constraints import SlaveConstraintParameters, driver_min_speed_rad_s
from nrmm.control.strategies.dp import (
    _BIG,
    DpGrid,
    DpProblem,
    DpSolution,
    _interp_columns,
    _soc_change,
    _Stage,
    _steps,
)
from nrmm.control.strategies.ecms import pack_v0_r

__all__ = ["SpeedDpSolution", "solve_speed_dp"]


@dataclass(frozen=True)
class SpeedDpSolution:
    """The optimum over speed and torque split (per DP step) and what it costs."""

    step_time_s: np.ndarray
    speed_rad_s: np.ndarray
    torque_ice_Nm: np.ndarray
    soc: np.ndarray  # at the end of each step
    fuel_g: float  # model fuel over the cycle
    soc_value_g: float  # λ = −∂V/∂SoC at the start, g per unit SoC
    relaxed_steps: int  # steps where no pair kept the ISG inside its limits at every sample
    solve_time_s: float
    n_speeds: int
    n_torques: int
    grid: DpGrid
    soc_start: float

    def replay_plan(self, cycle: pd.DataFrame, plant: HybridPlant) -> DpSolution:
        """The plan as :class:`~nrmm.control.strategies.dp.DpReplayStrategy` replays it: the
        speed demand the optimum's speed levels (held per step), the ICE torque its levels,
        the shaft torque the load at the measured speed (no planned acceleration torque: the
        optimum has none), its SoC trajectory to hold. A feasible run of the plan."""
        load = cycle["load_power_W"].to_numpy(float)
        m = round(self.grid.dt_s / plant.dt_s)
        speed = np.repeat(self.speed_rad_s, m)[: len(load)]
        state = plant.pack_model.initial_state()
        problem = DpProblem(
            dt_s=plant.dt_s, speed_rad_s=speed, torque_demand_Nm=load / speed,
            load_power_W=load, battery_degC=state.temperature_degC,
            voltage_V=pack_v0_r(plant.pack_model, state.soc, state.temperature_degC)[0],
        )  # fmt: skip
        return DpSolution(
            step_time_s=self.step_time_s, torque_ice_Nm=self.torque_ice_Nm,
            soc=np.concatenate([[self.soc_start], self.soc]), fuel_g=self.fuel_g,
            cost_g=self.fuel_g, soc_value_g=self.soc_value_g, soc_grid=np.array([]),
            value_start=np.array([]), relaxed_steps=self.relaxed_steps, samples_per_step=m,
            solve_time_s=self.solve_time_s, grid=self.grid, problem=problem,
        )  # fmt: skip


def _speed_floor(cycle: pd.DataFrame, plant: HybridPlant) -> np.ndarray:
    shaft = plant.config.shaft
    params = SlaveConstraintParameters()
    acc = cycle["accelerator"].to_numpy(float) if "accelerator" in cycle else None
    if acc is None:
        return np.full(len(cycle), shaft.speed_min_rad_s)
    return np.array([driver_min_speed_rad_s(a, shaft.speed_min_rad_s, params) for a in acc])


def _stage(
    plant: HybridPlant, load_W: np.ndarray, floor: np.ndarray, weight: np.ndarray,
    speeds: np.ndarray, torques: np.ndarray, voltage_V: float, dt: float, m: int, b: int,
) -> _Stage:  # fmt: skip
    """Fuel, admissibility and the ISG's DC power per sub-step of every (speed, torque) pair."""
    w, u = speeds[:, None, None], torques[None, :, None]
    t_isg = load_W[None, None, :] / w - u
    g = plant.isg.max_torque_Nm(speeds, voltage_V)[:, None, None]
    t_lo = plant.engine.min_torque_Nm(speeds)[:, None, None]
    t_hi = plant.engine.max_torque_Nm(speeds)[:, None, None]
    excess = np.maximum(np.abs(t_isg) - g, 0.0) + np.maximum(t_lo - u, 0.0)
    excess = np.maximum(excess, np.maximum(u - t_hi, 0.0)) * weight
    too_slow = (speeds[:, None] < floor[None, :] - 1e-9).any(axis=1)  # per speed level
    violation = excess.max(axis=2) + np.where(too_slow, _BIG, 0.0)[:, None]
    best = float(violation.min())
    admissible = (violation <= best + 1e-9).ravel()
    t_isg = np.clip(t_isg, -g, g)
    n_pairs = speeds.size * torques.size
    fuel = (plant.engine.fuel_rate_g_s(w[:, :, 0], u[:, :, 0]) * weight.sum() * dt).ravel()
    p_el = plant.isg.electrical_power_W(w, t_isg) * weight
    sub_dt = weight.reshape(m // b, b).sum(axis=1) * dt
    power = p_el.reshape(n_pairs, m // b, b).sum(axis=2) * dt / np.maximum(sub_dt, dt)
    return _Stage(fuel, fuel, admissible, power, sub_dt, best > 0.0)


def solve_speed_dp(
    cycle: pd.DataFrame,
    plant: HybridPlant | None = None,
    soc_start: float = 0.5,
    grid: DpGrid | None = None,
    n_speeds: int = 21,
) -> SpeedDpSolution:
    """The charge-sustaining optimum of ``cycle`` (a duty-cycle table with ``load_power_W`` and
    ``accelerator`` at the plant's sample time) over speed and torque split (module notes).

    ``grid``: the SoC grid, the DP step, the sub-steps and ``n_controls`` torque levels of
    :class:`~nrmm.control.strategies.dp.DpGrid` (its rate limits and emission weights are not
    used); ``n_speeds`` speed levels evenly over the shaft's window.
    """
    if plant is None:
        from nrmm.powertrain.plants import ParallelHybridPlant

        plant = ParallelHybridPlant()
    grid = grid if grid is not None else DpGrid()
    if "load_power_W" not in cycle:
        raise ValueError("cycle: expected a load_power_W column (a duty-cycle table)")
    if not (isinstance(n_speeds, int) and n_speeds >= 2):
        raise ValueError(f"n_speeds: expected an integer >= 2, got {n_speeds!r}")
    battery, shaft = plant.config.battery, plant.config.shaft
    if not battery.soc_min <= soc_start <= battery.soc_max:
        raise ValueError(
            f"soc_start: expected {battery.soc_min}..{battery.soc_max}, got {soc_start!r}"
        )
    start = time.perf_counter()
    load = cycle["load_power_W"].to_numpy(float)
    floor = _speed_floor(cycle, plant)
    dt = plant.dt_s
    m, b, n_steps = _steps(len(load), grid, dt)
    speeds = np.linspace(shaft.speed_min_rad_s, shaft.speed_max_rad_s, n_speeds)
    lo = float(plant.engine.min_torque_Nm(speeds).min())
    torques = np.linspace(lo, float(plant.engine.max_torque_Nm(speeds).max()), grid.n_controls)
    state = plant.pack_model.initial_state()
    voltage = pack_v0_r(plant.pack_model, state.soc, state.temperature_degC)[0]
    h = 2.0 * grid.soc_half_width / (grid.n_soc - 1)
    x0 = soc_start - grid.soc_half_width
    socs = x0 + h * np.arange(grid.n_soc)
    inside = (socs >= battery.soc_min - 1e-12) & (socs <= battery.soc_max + 1e-12)
    vr = np.array([pack_v0_r(plant.pack_model, s, state.temperature_degC) for s in socs])
    capacity = battery.capacity_Ah * 3600.0
    n = len(load)
    stages = []
    for k in range(n_steps):
        idx = np.minimum(np.arange(k * m, (k + 1) * m), n - 1)
        weight = (np.arange(k * m, (k + 1) * m) < n).astype(float)
        stages.append(_stage(plant, load[idx], floor[idx], weight, speeds, torques, voltage,
                             dt, m, b))  # fmt: skip
    values = np.empty((n_steps + 1, grid.n_soc))
    values[-1] = np.where(inside, grid.terminal_penalty_g * np.abs(socs - soc_start), _BIG)
    for k in range(n_steps - 1, -1, -1):  # Bellman's recursion over the SoC
        dsoc, ok = _soc_change(stages[k], vr[:, 0], vr[:, 1], battery, capacity)
        nxt = _interp_columns(np.repeat(values[k + 1][:, None], dsoc.shape[1], 1), x0, h,
                              socs[:, None] + dsoc)  # fmt: skip
        q = np.where(ok, stages[k].cost_g[None, :] + nxt, _BIG)
        values[k] = np.where(inside, np.minimum(q.min(axis=1), _BIG), _BIG)
    mid = (grid.n_soc - 1) // 2
    if values[0, mid] >= _BIG / 2:
        raise ValueError(f"cycle: no trajectory returns to SoC {soc_start} within the limits")
    w_plan, u_plan, soc_plan, fuel = _forward(stages, values, socs, x0, h, vr, battery,
                                              capacity, soc_start, speeds, torques)  # fmt: skip
    return SpeedDpSolution(
        step_time_s=np.arange(n_steps) * grid.dt_s,
        speed_rad_s=w_plan,
        torque_ice_Nm=u_plan,
        soc=soc_plan,
        fuel_g=fuel,
        soc_value_g=float(-(values[0, mid + 1] - values[0, mid - 1]) / (2.0 * h)),
        relaxed_steps=int(sum(s.relaxed for s in stages)),
        solve_time_s=time.perf_counter() - start,
        n_speeds=n_speeds,
        n_torques=grid.n_controls,
        grid=grid,
        soc_start=float(soc_start),
    )


def _forward(stages, values, socs, x0, h, vr, battery, capacity, soc, speeds, torques):
    """The optimal pairs from ``soc`` on, re-optimised at the continuous SoC of each step."""
    w_plan, u_plan, soc_plan, fuel = [], [], [], 0.0
    for k, stage in enumerate(stages):
        v0 = np.interp(soc, socs, vr[:, 0])
        r = np.interp(soc, socs, vr[:, 1])
        dsoc, ok = _soc_change(stage, np.array([v0]), np.array([r]), battery, capacity)
        nxt = _interp_columns(np.repeat(values[k + 1][:, None], dsoc.shape[1], 1), x0, h,
                              soc + dsoc)  # fmt: skip
        q = np.where(ok[0], stage.cost_g + nxt[0], _BIG)
        best = int(np.argmin(q))
        i, p = divmod(best, torques.size)
        w_plan.append(speeds[i])
        u_plan.append(torques[p])
        fuel += float(stage.fuel_g[best])
        soc = soc + float(dsoc[0, best])
        soc_plan.append(soc)
    if not math.isfinite(fuel):
        raise ValueError("speed DP: the forward pass left the grid")
    return np.array(w_plan), np.array(u_plan), np.array(soc_plan), fuel
