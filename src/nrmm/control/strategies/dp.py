"""The offline optimum: dynamic programming of the torque split on a known duty cycle.

Given the speed trajectory and the shaft torque of a reference run (any closed-loop run of
:func:`nrmm.simulation.simulate`), deterministic dynamic programming finds the ICE torque
trajectory that minimises the fuel (optionally plus weighted NOx and quasi-static soot) with
the battery charge sustaining, ``SoC_end = SoC_start``:

.. math::
    \\min_{u_0..u_{N-1}} \\sum_{k=0}^{N-1} \\sum_{j \\in k} t_s \\,
        \\big(\\dot m_f(\\omega_j, u_k) + w_{NOx} \\dot m_{NOx} + w_{soot} \\dot m_{soot}\\big)
    \\quad \\text{s.t.} \\quad \\mathrm{SoC}_{k+1} = \\mathrm{SoC}_k + f(\\mathrm{SoC}_k, u_k)

    V_N(\\mathrm{SoC}, \\cdot) = K \\, |\\mathrm{SoC} - \\mathrm{SoC}_{end}|, \\qquad
    V_k(\\mathrm{SoC}, u_{k-1}) = \\min_{u \\in B(u_{k-1})} \\; c_k(u)
        + V_{k+1}(\\mathrm{SoC} + f(\\mathrm{SoC}, u), u)

(Bellman's recursion backwards on a grid of SoC × previous ICE torque, ``B`` the levels the
ICE rate limits reach in one step, ``V_{k+1}`` linearly interpolated between the SoC nodes;
then a forward pass that re-optimises each stage at the continuous SoC). The terminal
constraint is an exact penalty: ``K`` = 1e5 g per unit SoC is two orders of magnitude above the
marginal value of charge (≈ 1-2 kg of fuel per unit SoC on this pack), so the optimum meets it
whenever it is feasible, and the interpolated value function stays finite.

**The plant in the DP** (each simplification a choice):

* state: the SoC and the previous ICE torque level, so the plan respects the ICE rate limit
  the slave's phlegmatisation imposes (500 N·m/s, 1500 N·m/s after 15 samples; without the
  band the optimum jumps by up to 700 N·m in 0.5 s). Measured on reference-1 (ECMS speed),
  the band changes the model fuel by < 0.01 g and the replayed fuel by 0.1 g: the rate limit
  costs the optimum almost nothing, and ``ice_rate_*_Nm_s = ±inf`` gives the SoC-only DP at
  the same cost per state. The speed is *given* (the
  reference run's), so it is no state; the ICE and ISG lags (τ = 0.1 s and 0.05 s) are short
  against the DP step and are neglected; the pack temperature moves with a time constant
  ``c_p / h_out`` ≈ 226 s and a few kelvin per cycle, so it is held at the reference run's mean
  (its effect on R is a few per cent).
* control: the next ICE torque level ``u_k`` (``n_controls`` levels over the engine's range),
  held over a DP step of ``dt_s`` (default 0.5 s: 50 plant samples, long against the lags,
  short against the load phases of 2-10 s; the master MPC uses 0.25 s), within the rate band
  from the previous level. At every plant sample j of the step the ISG supplies the rest of
  the reference's shaft torque, ``T_isg,j = T_ice,ref,j + T_isg,ref,j − u_k``; that sum
  reproduces the reference speed exactly (eq. 4.4), so fuel and the ISG's limits are evaluated
  at every 10 ms sample on the maps (no averaging of the load).
* SoC dynamics: the pack model of :mod:`nrmm.powertrain` through its protocol (``V = V_0 + R I``
  at every SoC node, the current root of ``P_el = −V I``, coulomb counting eq. 4.11 with the
  efficiencies of eq. 4.19), with the ISG's DC power averaged over sub-steps of
  ``soc_substep_s`` (0.05 s) inside the step.
* constraints: engine full-load/motoring torque and ISG peak torque at every sample, battery
  current and voltage limits per sub-step, SoC_min/SoC_max on the grid, the ICE rate band.
  Not modelled: the ramp *inside* a step (the replay ramps at the slave's rate) and the
  slave's derating bands; the replayed fuel therefore differs from the DP's model fuel, and
  both are reported.

A step where no constant ICE torque keeps the ISG inside its limits at every sample (a load
jump inside the step) is *relaxed*: the ISG torque is clipped at those samples, and the step is
counted in ``relaxed_steps``.

:class:`DpReplayStrategy` applies the optimal ICE torque in the 10 ms closed loop through the
slave MPC (as ``ecms`` and ``hybrid-rule``), with a proportional correction towards the DP's
SoC trajectory, so the DP's fuel is measured by the same plant and emission evaluation as every
other strategy.

**Why written here.** Searched for a maintained DP package for HEV energy management: DynaProg
(F. Miretti) and the dpm function of Sundström and Guzzella are MATLAB; ``stodynprog`` (PyPI,
0.1.1, 2015) is an unmaintained stochastic solver for generic systems on its own grid types;
``fastsim`` simulates vehicles but has no DP. None takes our plant's maps and pack protocol, and
the recursion itself is the ~80 lines below, vectorised over the SoC grid and the controls
(the rate band's sliding minimum is ``scipy.ndimage.minimum_filter1d``).

The dissertation's review (section 4.1.2) cites DP on simulation data as the way to the optimum
of a parallel hybrid truck, from which Lin et al. [92] extract a rule-based controller, and
warns that off-line optimisation needs the load in advance, which a non-road machine does not
know: here the DP is the benchmark that knows it.

References
----------
.. [92] C.-C. Lin, H. Peng, J. W. Grizzle, J.-M. Kang, "Power management strategy for a
   parallel hybrid electric truck", IEEE Trans. Control Systems Technology 11(6), 2003.
.. O. Sundström, L. Guzzella, "A generic dynamic programming Matlab function", IEEE CCA 2009.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy.ndimage import minimum_filter1d

from nrmm.control.base import CycleInput, HybridPlant, Observation, RunConfigurationError
from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.control.strategies.ecms import pack_v0_r
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.powertrain.parameters import BatteryParameters

__all__ = [
    "DpGrid",
    "DpProblem",
    "DpReplayStrategy",
    "DpSolution",
    "dp_problem_from_run",
    "solve_dp",
    "torque_levels",
]

_BIG = 1e12  # cost of an infeasible state (finite, so linear interpolation stays defined)


@dataclass(frozen=True)
class DpGrid:
    """Discretisation and cost weights of the DP.

    Parameters
    ----------
    dt_s : float
        DP step (a whole multiple of the plant's sample time).
    n_soc : int
        SoC nodes (odd, so SoC_start is the middle node).
    soc_half_width : float
        The grid spans SoC_start ± this (cut at SoC_min/SoC_max by infeasibility).
    n_controls : int
        ICE torque levels, evenly over the engine's torque range along the cycle.
    soc_substep_s : float
        Sub-step of the SoC integration inside a DP step.
    terminal_penalty_g : float
        K of the exact terminal penalty, g per unit SoC.
    nox_weight, soot_weight : float
        Grams of fuel per gram of NOx / of quasi-static soot in the cost (0: fuel only).
    ice_rate_max_Nm_s, ice_rate_min_Nm_s : float
        Rate limits of the ICE torque between DP steps (``±inf``: none). 1200 N·m/s is what
        the slave's phlegmatisation lets a ramp reach in 0.5 s (5 N·m per sample for 15
        samples, then 15 N·m per sample: 600 N·m); −5000 N·m/s its decrease limit.
    """

    dt_s: float = 0.5
    n_soc: int = 101
    soc_half_width: float = 0.05
    n_controls: int = 101
    soc_substep_s: float = 0.05
    terminal_penalty_g: float = 1e5
    nox_weight: float = 0.0
    soot_weight: float = 0.0
    ice_rate_max_Nm_s: float = 1200.0
    ice_rate_min_Nm_s: float = -5000.0

    def __post_init__(self) -> None:
        for name in ("dt_s", "soc_substep_s", "terminal_penalty_g"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"dp.{name}: expected a finite number > 0, got {value!r}")
        if not (isinstance(self.n_soc, int) and self.n_soc >= 3 and self.n_soc % 2 == 1):
            raise ValueError(f"dp.n_soc: expected an odd integer >= 3, got {self.n_soc!r}")
        if not (isinstance(self.n_controls, int) and self.n_controls >= 2):
            raise ValueError(f"dp.n_controls: expected an integer >= 2, got {self.n_controls!r}")
        if not 0.0 < self.soc_half_width <= 0.5:
            raise ValueError(
                f"dp.soc_half_width: expected 0 < value <= 0.5, got {self.soc_half_width!r}"
            )
        for name in ("nox_weight", "soot_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"dp.{name}: expected a finite number >= 0, got {value!r}")
        if not (self.ice_rate_max_Nm_s > 0 and self.ice_rate_min_Nm_s < 0):
            raise ValueError(
                f"dp: expected ice_rate_max_Nm_s > 0 > ice_rate_min_Nm_s, got "
                f"{self.ice_rate_max_Nm_s!r}, {self.ice_rate_min_Nm_s!r}"
            )
        if self.soc_substep_s > self.dt_s:
            raise ValueError(
                f"dp.soc_substep_s: expected <= dt_s = {self.dt_s}, got {self.soc_substep_s!r}"
            )


@dataclass(frozen=True)
class DpProblem:
    """The known cycle at the plant's sample time, as the DP needs it.

    Parameters
    ----------
    dt_s : float
        Plant sample time (0.01 s).
    speed_rad_s : ndarray (N,)
        Shaft speed of the reference run.
    torque_demand_Nm : ndarray (N,)
        Shaft torque the engine and ISG deliver together (T_ice + T_isg of the reference).
    load_power_W : ndarray (N,)
        The cycle's load (for the replay's speed feedback).
    battery_degC : float
        Pack temperature held in the DP.
    voltage_V : float
        DC voltage for the ISG's torque limit.
    """

    dt_s: float
    speed_rad_s: np.ndarray
    torque_demand_Nm: np.ndarray
    load_power_W: np.ndarray
    battery_degC: float
    voltage_V: float

    def __post_init__(self) -> None:
        n = np.asarray(self.speed_rad_s).shape
        if len(n) != 1 or n[0] < 1:
            raise ValueError(f"speed_rad_s: expected a 1-D array, got shape {n}")
        for name in ("torque_demand_Nm", "load_power_W"):
            shape = np.asarray(getattr(self, name)).shape
            if shape != n:
                raise ValueError(f"{name}: expected shape {n}, got {shape}")
        if not np.all(np.isfinite(self.speed_rad_s)) or np.any(np.asarray(self.speed_rad_s) <= 0):
            raise ValueError("speed_rad_s: expected finite positive speeds (a stalled run?)")
        if not np.all(np.isfinite(self.torque_demand_Nm)):
            raise ValueError("torque_demand_Nm: expected finite values")


def dp_problem_from_run(
    table: pd.DataFrame, plant: HybridPlant, battery_degC: float | None = None
) -> DpProblem:
    """The DP problem of a reference run's results table (``SimulationResult.table``).

    The shaft torque is ``T_ice + T_isg`` of the run; the battery temperature and DC voltage
    default to the run's mean (or the pack's initial state for a conventional run).
    """
    for column in ("speed_rad_s", "torque_ice_Nm", "torque_isg_Nm", "load_power_W", "stalled"):
        if column not in table.columns:
            raise ValueError(f"table: expected column {column!r} of a results table")
    if bool(table["stalled"].any()):
        raise ValueError("table: the reference run stalled; the DP needs a running speed")
    state = plant.pack_model.initial_state()
    degC = battery_degC
    if degC is None:
        run_deg = table["battery_degC"].to_numpy(float) if "battery_degC" in table else np.array([])
        degC = float(np.nanmean(run_deg)) if np.isfinite(run_deg).any() else state.temperature_degC
    volt = table["voltage_V"].to_numpy(float) if "voltage_V" in table else np.array([np.nan])
    voltage = (
        float(np.nanmean(volt))
        if np.isfinite(volt).any()
        else pack_v0_r(plant.pack_model, *state)[0]
    )
    return DpProblem(
        dt_s=plant.dt_s,
        speed_rad_s=table["speed_rad_s"].to_numpy(float),
        torque_demand_Nm=(table["torque_ice_Nm"] + table["torque_isg_Nm"]).to_numpy(float),
        load_power_W=table["load_power_W"].to_numpy(float),
        battery_degC=degC,
        voltage_V=voltage,
    )


class _Stage(NamedTuple):
    """What one DP step needs, independent of the SoC (n_u ICE levels, n_b sub-steps)."""

    cost_g: np.ndarray  # cost of each level over the step (n_u,)
    fuel_g: np.ndarray  # fuel alone (n_u,)
    admissible: np.ndarray  # level keeps engine and ISG in their limits (n_u,)
    power_W: np.ndarray  # ISG DC power per sub-step (n_u, n_b)
    sub_dt_s: np.ndarray  # sub-step durations (n_b,)
    relaxed: bool  # no level was exactly admissible: the least violating ones are


@dataclass(frozen=True)
class DpSolution:
    """The optimal split and what it costs.

    Attributes
    ----------
    step_time_s : ndarray (n_steps,)
        Start of every DP step (from the start of the cycle).
    torque_ice_Nm : ndarray (n_steps,)
        Optimal ICE torque per step.
    soc : ndarray (n_steps + 1,)
        SoC at the step boundaries along the optimum (the DP's model).
    fuel_g, cost_g : float
        Fuel and total cost (fuel + weighted emissions) of the optimum in the DP's model.
    soc_value_g : float
        −dV_0/dSoC at SoC_start: fuel the optimum saves per unit of extra initial SoC (the
        marginal value of stored charge on this cycle, g per unit SoC; used to correct other
        runs' fuel for their ΔSoC).
    soc_grid, value_start : ndarray (n_soc,)
        The grid and the optimal cost-to-go from every SoC at the start.
    relaxed_steps : int
        Steps where the ISG limit was clipped (see the module docstring).
    samples_per_step : int
    solve_time_s : float
    grid : DpGrid
    problem : DpProblem
    """

    step_time_s: np.ndarray
    torque_ice_Nm: np.ndarray
    soc: np.ndarray
    fuel_g: float
    cost_g: float
    soc_value_g: float
    soc_grid: np.ndarray
    value_start: np.ndarray
    relaxed_steps: int
    samples_per_step: int
    solve_time_s: float
    grid: DpGrid
    problem: DpProblem

    def sample_torque_ice_Nm(self) -> np.ndarray:
        """The optimal ICE torque at every plant sample (N,)."""
        n = len(self.problem.speed_rad_s)
        return np.repeat(self.torque_ice_Nm, self.samples_per_step)[:n]

    def sample_soc(self) -> np.ndarray:
        """The DP's SoC at every plant sample (N,), linear inside each step."""
        n, m = len(self.problem.speed_rad_s), self.samples_per_step
        t = np.arange(n) / m
        return np.interp(t, np.arange(len(self.soc)), self.soc)


def _steps(n_samples: int, grid: DpGrid, dt_s: float) -> tuple[int, int, int]:
    m = round(grid.dt_s / dt_s)
    b = round(grid.soc_substep_s / dt_s)
    if abs(m * dt_s - grid.dt_s) > 1e-9 or m < 1:
        raise ValueError(f"dp.dt_s: expected a whole multiple of {dt_s} s, got {grid.dt_s!r}")
    if abs(b * dt_s - grid.soc_substep_s) > 1e-9 or b < 1 or m % b:
        raise ValueError(
            f"dp.soc_substep_s: expected a multiple of {dt_s} s dividing dt_s, "
            f"got {grid.soc_substep_s!r}"
        )
    return m, b, -(-n_samples // m)


def torque_levels(plant: HybridPlant, problem: DpProblem, n_levels: int) -> np.ndarray:
    """The ICE torque grid: ``n_levels`` even steps over the engine's range along the cycle."""
    w = problem.speed_rad_s
    lo = float(plant.engine.min_torque_Nm(w).min())
    hi = float(plant.engine.max_torque_Nm(w).max())
    return np.linspace(lo, hi, n_levels)


def _stage(
    plant: HybridPlant, problem: DpProblem, grid: DpGrid, levels: np.ndarray, k: int, m: int, b: int
) -> _Stage:
    """Cost, admissibility and the ISG's DC power per sub-step of every ICE level in step k."""
    n = len(problem.speed_rad_s)
    idx = np.minimum(np.arange(k * m, (k + 1) * m), n - 1)
    weight = (np.arange(k * m, (k + 1) * m) < n).astype(float)
    w, t_req = problem.speed_rad_s[idx], problem.torque_demand_Nm[idx]
    u = levels[:, None]
    g = plant.isg.max_torque_Nm(w, problem.voltage_V)
    t_lo, t_hi = plant.engine.min_torque_Nm(w), plant.engine.max_torque_Nm(w)
    excess = np.maximum(np.abs(t_req - u) - g, 0.0) + np.maximum(t_lo - u, 0.0)
    violation = (np.maximum(excess, np.maximum(u - t_hi, 0.0)) * weight).max(axis=1)
    best = float(violation.min())
    admissible = violation <= best + 1e-9  # if none is exact: the least violating (relaxed)
    t_isg = np.clip(t_req[None, :] - u, -g, g)
    dt = problem.dt_s
    if grid.nox_weight or grid.soot_weight:
        rates = plant.engine.emission_rates(w[None, :], u + 0.0 * w[None, :])
        fuel_rate = rates["fuel_g_s"]
        rate = fuel_rate + grid.nox_weight * rates["nox_g_s"] + grid.soot_weight * rates["soot_g_s"]
    else:
        fuel_rate = rate = plant.engine.fuel_rate_g_s(w[None, :], u)
    p_el = plant.isg.electrical_power_W(w[None, :], t_isg) * weight
    sub_dt = weight.reshape(m // b, b).sum(axis=1) * dt
    power = p_el.reshape(levels.size, m // b, b).sum(axis=2) * dt / np.maximum(sub_dt, dt)
    return _Stage(rate @ weight * dt, fuel_rate @ weight * dt, admissible, power, sub_dt, best > 0)


def _soc_change(
    stage: _Stage, v0: np.ndarray, r: np.ndarray, battery: BatteryParameters, capacity_A_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """ΔSoC and feasibility for SoCs with ``(V_0, R)`` (n_s,) and all levels: (n_s, n_u)."""
    v0_, r_ = v0[:, None, None], r[:, None, None]
    p = stage.power_W[None, :, :]
    disc = v0_ * v0_ - 4.0 * r_ * p
    current = (-v0_ + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * r_)  # P_el = −(V_0 + R I) I
    volt = v0_ + r_ * current
    ok = (
        (disc >= 0)
        & (current >= battery.current_min_A)
        & (current <= battery.current_max_A)
        & (volt >= battery.voltage_min_V)
        & (volt <= battery.voltage_max_V)
    ).all(axis=2)
    eta = np.where(current > 0, battery.charge_efficiency, battery.discharge_efficiency)
    dsoc = (eta * current * stage.sub_dt_s).sum(axis=2) / capacity_A_s  # eq. 4.11, 4.19
    return dsoc, ok & stage.admissible[None, :]


def _interp_columns(values: np.ndarray, x0: float, h: float, x: np.ndarray) -> np.ndarray:
    """``values[:, j]`` interpolated at SoCs ``x[:, j]`` on the grid ``x0 + h i``; _BIG outside."""
    f = (x - x0) / h
    n = values.shape[0]
    i = np.clip(np.floor(f).astype(int), 0, n - 2)
    a = f - i
    col = np.arange(values.shape[1])[None, :]
    out = (1.0 - a) * values[i, col] + a * values[i + 1, col]
    return np.where((f >= -1e-9) & (f <= n - 1 + 1e-9), out, _BIG)


def _band_min(q: np.ndarray, down: int, up: int) -> np.ndarray:
    """``out[:, p] = min q[:, p − down .. p + up]``: the best next level from level p."""
    n = q.shape[1]
    down, up = min(down, n - 1), min(up, n - 1)
    size = down + up + 1
    return minimum_filter1d(q, size, axis=1, mode="constant", cval=_BIG, origin=down - size // 2)


def _rate_band(grid: DpGrid, levels: np.ndarray) -> tuple[int, int]:
    """The level steps down and up one DP step may take (the ICE rate limits)."""
    step = levels[1] - levels[0]
    n = levels.size
    up = grid.ice_rate_max_Nm_s * grid.dt_s / step
    down = -grid.ice_rate_min_Nm_s * grid.dt_s / step
    return (n if math.isinf(down) else int(down + 1e-9)), (n if math.isinf(up) else int(up + 1e-9))


def solve_dp(
    problem: DpProblem,
    plant: HybridPlant,
    soc_start: float,
    soc_end: float | None = None,
    grid: DpGrid | None = None,
    torque_ice_start_Nm: float = 0.0,
) -> DpSolution:
    """The optimal ICE torque trajectory on ``problem`` for ``plant`` (a ParallelHybridPlant).

    Parameters
    ----------
    problem : DpProblem
        From :func:`dp_problem_from_run`.
    plant : ParallelHybridPlant
        Engine, ISG, pack and battery limits.
    soc_start : float
        Initial SoC.
    soc_end : float, optional
        Terminal SoC (default ``soc_start``: charge sustaining).
    grid : DpGrid, optional
    torque_ice_start_Nm : float
        ICE torque before the first step (the rate limit starts from its nearest level; the
        plant starts at 0).

    Raises
    ------
    ValueError
        For bad input, or when no trajectory reaches ``soc_end`` within the limits.
    """
    grid = grid if grid is not None else DpGrid()
    battery = plant.config.battery
    if not battery.soc_min <= soc_start <= battery.soc_max:
        raise ValueError(
            f"soc_start: expected {battery.soc_min}..{battery.soc_max}, got {soc_start!r}"
        )
    soc_end = soc_start if soc_end is None else soc_end
    if not (battery.soc_min <= soc_end <= battery.soc_max):
        raise ValueError(f"soc_end: expected {battery.soc_min}..{battery.soc_max}, got {soc_end!r}")
    if abs(soc_end - soc_start) > grid.soc_half_width:
        raise ValueError(
            f"soc_end: expected within soc_start ± {grid.soc_half_width}, got {soc_end!r}"
        )
    start = time.perf_counter()
    m, b, n_steps = _steps(len(problem.speed_rad_s), grid, problem.dt_s)
    h = 2.0 * grid.soc_half_width / (grid.n_soc - 1)
    x0 = soc_start - grid.soc_half_width
    socs = x0 + h * np.arange(grid.n_soc)
    inside = (socs >= battery.soc_min - 1e-12) & (socs <= battery.soc_max + 1e-12)
    vr = np.array([pack_v0_r(plant.pack_model, s, problem.battery_degC) for s in socs])
    capacity = battery.capacity_Ah * 3600.0
    levels = torque_levels(plant, problem, grid.n_controls)
    down, up = _rate_band(grid, levels)
    stages = [_stage(plant, problem, grid, levels, k, m, b) for k in range(n_steps)]
    values = np.empty((n_steps + 1, grid.n_soc, levels.size), dtype=np.float32)
    v_next = np.repeat((grid.terminal_penalty_g * np.abs(socs - soc_end))[:, None], levels.size, 1)
    v_next[~inside] = _BIG  # V_N: exact penalty on the terminal SoC
    values[-1] = v_next
    for k in range(n_steps - 1, -1, -1):  # Bellman's recursion over (SoC, previous ICE level)
        dsoc, ok = _soc_change(stages[k], vr[:, 0], vr[:, 1], battery, capacity)
        q = stages[k].cost_g[None, :] + _interp_columns(v_next, x0, h, socs[:, None] + dsoc)
        v_next = np.minimum(_band_min(np.where(ok, q, _BIG), down, up), _BIG)
        v_next[~inside] = _BIG
        values[k] = v_next
    mid = (grid.n_soc - 1) // 2
    p0 = int(np.argmin(np.abs(levels - torque_ice_start_Nm)))
    if values[0, mid, p0] >= _BIG / 2:
        raise ValueError(
            f"soc_end: no trajectory reaches {soc_end} from {soc_start} within the limits"
        )
    u, soc, fuel, cost = _forward(
        stages, values, levels, (down, up), socs, vr, battery, capacity, soc_start, p0
    )
    return DpSolution(
        step_time_s=np.arange(n_steps) * grid.dt_s,
        torque_ice_Nm=u,
        soc=soc,
        fuel_g=fuel,
        cost_g=cost,
        soc_value_g=float(-(float(values[0, mid + 1, p0]) - values[0, mid - 1, p0]) / (2.0 * h)),
        soc_grid=socs,
        value_start=values[0, :, p0].astype(float),
        relaxed_steps=int(sum(s.relaxed for s in stages)),
        samples_per_step=m,
        solve_time_s=time.perf_counter() - start,
        grid=grid,
        problem=problem,
    )


def _forward(
    stages: list[_Stage],
    values: np.ndarray,
    levels: np.ndarray,
    band: tuple[int, int],
    socs: np.ndarray,
    vr: np.ndarray,
    battery: BatteryParameters,
    capacity: float,
    soc_start: float,
    p0: int,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Forward pass at the continuous SoC, re-optimising every stage on the value function."""
    n_steps = len(stages)
    x0, h = float(socs[0]), float(socs[1] - socs[0])
    u = np.empty(n_steps)
    soc = np.empty(n_steps + 1)
    soc[0], p = soc_start, p0
    fuel = cost = 0.0
    for k, stage in enumerate(stages):
        v0 = np.interp(soc[k], socs, vr[:, 0])
        r = np.interp(soc[k], socs, vr[:, 1])
        dsoc, ok = _soc_change(stage, np.array([v0]), np.array([r]), battery, capacity)
        q = stage.cost_g + _interp_columns(values[k + 1].astype(float), x0, h, soc[k] + dsoc)[0]
        reach = np.zeros(levels.size, bool)
        reach[max(0, p - band[0]) : p + band[1] + 1] = True
        p = int(np.argmin(np.where(ok[0] & reach, q, _BIG)))
        u[k], soc[k + 1] = levels[p], soc[k] + dsoc[0, p]
        fuel += float(stage.fuel_g[p])
        cost += float(stage.cost_g[p])
    return u, soc, fuel, cost


@dataclass(kw_only=True)
class DpReplayStrategy(SlaveDrivenStrategy):
    """The DP's optimal split in the 10 ms closed loop, through the slave MPC (``dp-replay``).

    Per sample k: ``ω_dmd`` = the reference speed; the shaft torque demand is the reference's
    acceleration torque plus the load torque at the measured speed; the ICE demand is the DP's
    torque plus ``soc_gain_W · (SoC_DP(k) − SoC)/ω`` (holds the DP's SoC trajectory against
    model error); the ISG takes the rest after what the ICE can reach this sample (eq. 4.13),
    clipped to its structured window. Asking the slave for a rate-limited ICE torque instead
    made it lag further (its own move penalty R_s slows it below the rate limit): the SoC
    drifted by 0.07 on reference-1.

    Parameters
    ----------
    solution : DpSolution
        From :func:`solve_dp` on the same cycle (and repetitions) as the run.
    soc_gain_W : float
        W of extra ICE power per unit SoC below the DP's SoC trajectory (>= 0).
    slave, backend : as :class:`nrmm.control.EcmsStrategy`.
    """

    solution: DpSolution
    soc_gain_W: float = 1e6
    name: str = "dp-replay"

    def _start(self, plant: HybridPlant, first: CycleInput) -> float:
        sol = self.solution
        if not isinstance(sol, DpSolution):  # a run-time check: dataclasses do not type-check
            raise TypeError(f"solution: expected a DpSolution, got {type(sol).__name__}")
        if not (math.isfinite(self.soc_gain_W) and self.soc_gain_W >= 0):
            raise ValueError(f"soc_gain_W: expected a number >= 0, got {self.soc_gain_W!r}")
        soc0 = plant.pack_model.initial_state().soc
        if abs(soc0 - sol.soc[0]) > 1e-9:
            raise ValueError(
                f"solution: solved from SoC {sol.soc[0]}, but the plant starts at {soc0}"
            )
        p = sol.problem
        self.ice_plan_ = sol.sample_torque_ice_Nm()
        self.soc_plan_ = sol.sample_soc()
        w = p.speed_rad_s
        self.inertia_torque_Nm_ = p.torque_demand_Nm - p.load_power_W / w
        self.k_ = 0
        return float(w[0])

    def _demands(
        self, obs: Observation, limits: SlaveLimits, predicted_load_W: np.ndarray | None
    ) -> tuple[float, float, float]:
        k = self.k_
        p = self.solution.problem
        if k >= len(p.speed_rad_s):
            raise RunConfigurationError(
                f"cycle: the DP solution covers {len(p.speed_rad_s)} samples, the run is longer"
            )
        self.k_ += 1
        c = self.plant_.config
        w = obs.speed_rad_s
        w_dmd = min(max(float(p.speed_rad_s[k]), limits.speed_min_rad_s), c.shaft.speed_max_rad_s)
        t_dmd = float(self.inertia_torque_Nm_[k]) + obs.load_power_W / w
        t_ice = float(self.ice_plan_[k]) + self.soc_gain_W * (self.soc_plan_[k] - obs.soc) / w
        t_ice, t_isg = self._split_demands(t_ice, t_dmd, limits)
        return w_dmd, t_ice, t_isg
