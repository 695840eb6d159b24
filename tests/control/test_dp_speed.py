"""The speed-aware offline optimum: Bellman's recursion against brute force, its constraints,
and the bound it gives."""

import numpy as np
import pytest

from nrmm.control.strategies.dp import DpGrid, _soc_change, _steps
from nrmm.control.strategies.dp_speed import _speed_floor, _stage, solve_speed_dp
from nrmm.control.strategies.ecms import pack_v0_r
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.fixture(scope="module")
def short_cycle():
    return reference_cycle(1).iloc[1200:1400].reset_index(drop=True)  # 2 s under load


def _brute_force_cost(plant, cycle, grid, n_speeds, soc0):
    """The least fuel + terminal penalty over every sequence of (speed, torque) pairs, the SoC
    carried exactly (no grid; V_0 and R from the pack at each SoC): what the DP approximates.
    The sequences are expanded step by step as arrays (n_pairs ** k of them after step k)."""
    load = cycle["load_power_W"].to_numpy(float)
    floor = _speed_floor(cycle, plant)
    m, b, n_steps = _steps(len(load), grid, plant.dt_s)
    shaft, battery = plant.config.shaft, plant.config.battery
    speeds = np.linspace(shaft.speed_min_rad_s, shaft.speed_max_rad_s, n_speeds)
    lo = float(plant.engine.min_torque_Nm(speeds).min())
    torques = np.linspace(lo, float(plant.engine.max_torque_Nm(speeds).max()), grid.n_controls)
    state = plant.pack_model.initial_state()
    voltage = pack_v0_r(plant.pack_model, state.soc, state.temperature_degC)[0]
    table_soc = np.linspace(soc0 - 0.01, soc0 + 0.01, 2001)
    table = np.array([pack_v0_r(plant.pack_model, x, state.temperature_degC) for x in table_soc])
    soc, cost = np.array([soc0]), np.array([0.0])
    for k in range(n_steps):
        idx = np.arange(k * m, (k + 1) * m)
        stage = _stage(plant, load[idx], floor[idx], np.ones(m), speeds, torques, voltage,
                       plant.dt_s, m, b)  # fmt: skip
        v0, r = np.interp(soc, table_soc, table[:, 0]), np.interp(soc, table_soc, table[:, 1])
        dsoc, ok = _soc_change(stage, v0, r, battery, battery.capacity_Ah * 3600.0)
        cost = np.where(ok, cost[:, None] + stage.fuel_g[None, :], np.inf).ravel()
        soc = (soc[:, None] + dsoc).ravel()
    return float(np.min(cost + grid.terminal_penalty_g * np.abs(soc - soc0)))


def test_the_recursion_finds_the_brute_force_optimum(plant, short_cycle):
    # the value function is interpolated between SoC nodes: with the terminal penalty's slope K
    # the DP can miss the optimum by about K h, so the grid is fine against the 2 s cycle's ΔSoC
    grid = DpGrid(n_controls=4, n_soc=201, soc_half_width=0.005, terminal_penalty_g=1e4)
    n_speeds = 3
    solution = solve_speed_dp(short_cycle, plant, 0.5, grid, n_speeds)
    assert len(solution.step_time_s) == 4  # 12 pairs per step: 20 736 sequences
    brute = _brute_force_cost(plant, short_cycle, grid, n_speeds, 0.5)
    dp_cost = solution.fuel_g + grid.terminal_penalty_g * abs(solution.soc[-1] - 0.5)
    assert np.isfinite(brute)
    assert dp_cost >= brute - 1e-6  # the DP's sequence is one of those searched
    h = 2.0 * grid.soc_half_width / (grid.n_soc - 1)
    assert dp_cost <= brute + grid.terminal_penalty_g * h  # and, up to that, the best


def test_the_plan_keeps_the_speed_floor_and_sustains_the_charge(plant, short_cycle):
    solution = solve_speed_dp(short_cycle, plant, 0.5, DpGrid(n_controls=21), n_speeds=11)
    floor = _speed_floor(short_cycle, plant)
    m = round(0.5 / plant.dt_s)
    planned = np.repeat(solution.speed_rad_s, m)[: len(floor)]
    assert np.all(planned >= floor - 1e-9)
    assert abs(solution.soc[-1] - 0.5) < 1e-3


def test_bad_input_is_refused(plant, short_cycle):
    with pytest.raises(ValueError, match="load_power_W"):
        solve_speed_dp(short_cycle.drop(columns="load_power_W"), plant)
    with pytest.raises(ValueError, match="n_speeds"):
        solve_speed_dp(short_cycle, plant, n_speeds=1)
    with pytest.raises(ValueError, match="soc_start"):
        solve_speed_dp(short_cycle, plant, soc_start=1.5)


@pytest.mark.slow
def test_the_bound_lies_below_the_real_time_strategies_and_its_replay(plant):
    from nrmm.control import make_strategy
    from nrmm.control.strategies.dp import DpReplayStrategy
    from nrmm.simulation import simulate

    cycle = reference_cycle(1)
    solution = solve_speed_dp(cycle, plant)
    lam = solution.soc_value_g
    replay = simulate(cycle, DpReplayStrategy(solution=solution.replay_plan(cycle, plant)), plant)
    runs = {"replay": replay.summary}
    for name in ("hybrid-rule", "ecms"):
        runs[name] = simulate(cycle, make_strategy(name), ParallelHybridPlant()).summary
    for name, s in runs.items():
        assert not s["stalled"], name
        assert solution.fuel_g < s["fuel_g"] - lam * s["delta_soc"], name
