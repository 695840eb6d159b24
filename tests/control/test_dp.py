"""Dynamic programming: a tiny problem against brute-force enumeration, the terminal
constraint, the marginal value of charge, the ordering DP <= ECMS <= conventional, the replay."""

import itertools
import math

import numpy as np
import pandas as pd
import pytest

from nrmm.control.strategies.dp import (
    DpGrid,
    DpProblem,
    DpReplayStrategy,
    dp_problem_from_run,
    solve_dp,
)
from nrmm.control.strategies.ecms import EcmsStrategy
from nrmm.cycles import generate_cycle, reference_cycle
from nrmm.powertrain import ConventionalPlant, PackState, ParallelHybridPlant
from nrmm.simulation import ConventionalStrategy, simulate
from tests.conftest import ecm_plant


@pytest.fixture(scope="module")
def plant():
    # the ECM pack: the DP's battery model is the plant's, so its optimum is the plant's too
    # (on the LMN pack it is the optimum of the controllers' tables, not a bound on the plant)
    return ecm_plant()


@pytest.fixture(scope="module")
def ecms_run(plant):
    return simulate(reference_cycle(1), EcmsStrategy(), plant)


@pytest.fixture(scope="module")
def solution(plant, ecms_run):
    return solve_dp(dp_problem_from_run(ecms_run.table, plant), plant, 0.5)


def _tiny_problem(seed: int = 5) -> DpProblem:
    rng = np.random.default_rng(seed)
    n = 20  # 4 DP steps of 0.05 s
    speed = np.repeat(rng.uniform(125.0, 160.0, 4), 5) + rng.normal(0.0, 0.5, n)
    torque = np.repeat(rng.uniform(150.0, 1100.0, 4), 5) + rng.normal(0.0, 20.0, n)
    return DpProblem(0.01, speed, torque, torque * speed, 25.0, 630.0)


def _brute_force(plant, problem, grid, soc_start, soc_end):
    """Every ICE level sequence, simulated with the scalar plant functions (independent)."""
    w, t_req = problem.speed_rad_s, problem.torque_demand_Nm
    lo = float(plant.engine.min_torque_Nm(w).min())
    hi = float(plant.engine.max_torque_Nm(w).max())
    levels = np.linspace(lo, hi, grid.n_controls)
    b = plant.config.battery
    capacity = b.capacity_Ah * 3600.0
    best: tuple[float, list[float]] = (math.inf, [])
    for seq in itertools.product(range(grid.n_controls), repeat=4):
        prev, soc, total = float(levels[np.argmin(np.abs(levels))]), soc_start, 0.0
        for k, p in enumerate(seq):
            u = float(levels[p])
            if not (
                grid.ice_rate_min_Nm_s * grid.dt_s - 1e-9
                <= u - prev
                <= grid.ice_rate_max_Nm_s * grid.dt_s + 1e-9
            ):
                break
            j = slice(5 * k, 5 * k + 5)
            t_min, t_max = plant.engine.min_torque_Nm(w[j]), plant.engine.max_torque_Nm(w[j])
            g = plant.isg.max_torque_Nm(w[j], problem.voltage_V)
            if np.any(np.abs(t_req[j] - u) > g) or np.any(u < t_min) or np.any(u > t_max):
                break
            total += float(np.sum(plant.engine.fuel_rate_g_s(w[j], u)) * 0.01)
            pairs = zip(w[j], t_req[j], strict=True)
            p_el = np.mean([plant.isg.electrical_power_scalar(wj, tj - u) for wj, tj in pairs])
            state = PackState(soc, problem.battery_degC)
            current, ok = plant.pack.current_for_power_A(state, float(p_el))
            voltage = plant.pack.voltage_V(state, current)
            if not (ok and b.current_min_A <= current <= b.current_max_A):
                break
            if not b.voltage_min_V <= voltage <= b.voltage_max_V:
                break
            eta = b.charge_efficiency if current > 0 else b.discharge_efficiency
            soc += eta * current * grid.dt_s / capacity
            prev = u
        else:
            total += grid.terminal_penalty_g * abs(soc - soc_end)
            if total < best[0]:
                best = (total, [float(levels[p]) for p in seq])
    return best


@pytest.mark.slow
def test_tiny_problem_equals_brute_force_enumeration(plant):
    problem = _tiny_problem()
    grid = DpGrid(
        dt_s=0.05, soc_substep_s=0.05, n_controls=7, n_soc=2001, soc_half_width=0.002,
        terminal_penalty_g=3000.0, ice_rate_max_Nm_s=8000.0, ice_rate_min_Nm_s=-20000.0,
    )  # fmt: skip
    for soc_end in (0.5, 0.5004):
        total, sequence = _brute_force(plant, problem, grid, 0.5, soc_end)
        sol = solve_dp(problem, plant, 0.5, soc_end, grid)
        assert sol.relaxed_steps == 0
        np.testing.assert_allclose(sol.torque_ice_Nm, sequence)
        dp_total = sol.cost_g + grid.terminal_penalty_g * abs(sol.soc[-1] - soc_end)
        assert dp_total == pytest.approx(total, rel=1e-6)


@pytest.mark.slow
def test_dp_meets_the_terminal_constraint_and_the_rate_band(solution, plant):
    b = plant.config.battery
    assert abs(solution.soc[-1] - solution.soc[0]) < 2e-4
    assert b.soc_min <= solution.soc.min() and solution.soc.max() <= b.soc_max
    assert solution.relaxed_steps == 0 and solution.fuel_g > 0
    du = np.diff(solution.torque_ice_Nm)
    assert du.max() <= 1200.0 * 0.5 + 1e-9 and du.min() >= -5000.0 * 0.5 - 1e-9
    assert len(solution.sample_torque_ice_Nm()) == len(solution.problem.speed_rad_s)


@pytest.mark.slow
def test_other_terminal_soc_costs_its_marginal_value(plant, ecms_run):
    problem = dp_problem_from_run(ecms_run.table.iloc[:2000], plant)
    base = solve_dp(problem, plant, 0.5)
    delta = 0.004
    up = solve_dp(problem, plant, 0.5, 0.5 + delta)
    assert up.soc[-1] == pytest.approx(0.5 + delta, abs=2e-4)
    # ending higher costs the marginal value of the extra charge
    assert up.fuel_g - base.fuel_g == pytest.approx(base.soc_value_g * delta, rel=0.25)
    # starting higher (same end) saves it: the value function's slope
    richer = solve_dp(problem, plant, 0.5 + delta, 0.5)
    assert base.fuel_g - richer.fuel_g == pytest.approx(base.soc_value_g * delta, rel=0.25)
    assert 500.0 < base.soc_value_g < 3000.0  # g per unit SoC (≈ 20 MJ chemical per unit SoC)


def _ordering(plant, cycle, ecms_run, solution):
    replay = simulate(cycle, DpReplayStrategy(solution=solution), plant)
    conventional = simulate(
        cycle, ConventionalStrategy(), ConventionalPlant(engine=plant.engine)
    ).summary
    lam = solution.soc_value_g

    def corrected(summary):  # fuel at ΔSoC = 0: the run pays for the charge it used
        return summary["fuel_g"] - lam * summary["delta_soc"]

    r = replay.summary
    assert not r["stalled"] and r["fallback_count"] == 0 and abs(r["delta_soc"]) < 0.006
    assert not conventional["stalled"] and not ecms_run.summary["stalled"]
    assert solution.fuel_g <= corrected(ecms_run.summary)
    # the replay runs the DP's plan through the slave and the plant: a feasible run, not the
    # model optimum, so it may end a few hundredths of a gram above ECMS (0.1 % tolerance)
    assert corrected(r) <= corrected(ecms_run.summary) * (1.0 + 1e-3)
    assert corrected(ecms_run.summary) <= conventional["fuel_g"]
    speed_error = replay.table["speed_rad_s"].to_numpy() - solution.problem.speed_rad_s
    assert np.sqrt(np.mean(speed_error**2)) < 8.0  # the replay follows the reference speed


@pytest.mark.slow
def test_ordering_dp_ecms_conventional_at_equal_soc(plant, ecms_run, solution):
    _ordering(plant, reference_cycle(1), ecms_run, solution)


@pytest.mark.slow
@pytest.mark.parametrize(("cycle_type", "seed"), [("v", 4), ("load-carry", 5)])
def test_ordering_holds_on_generated_cycles(plant, cycle_type, seed):
    cycle = generate_cycle(cycle_type, 40.0, seed=seed)
    ecms_run = simulate(cycle, EcmsStrategy(), plant)
    solution = solve_dp(dp_problem_from_run(ecms_run.table, plant), plant, 0.5)
    _ordering(plant, cycle, ecms_run, solution)


@pytest.mark.slow
def test_replay_refuses_a_mismatched_run(plant, solution):
    with pytest.raises(ValueError, match="cycle"):
        simulate(
            pd.concat([reference_cycle(1)] * 2, ignore_index=True).assign(
                time_s=lambda t: np.arange(len(t)) * 0.01
            ),
            DpReplayStrategy(solution=solution),
            plant,
        )
    other = ParallelHybridPlant(
        config=plant.config.__class__(
            battery=plant.config.battery.__class__(initial_soc=0.6),
        )
    )
    with pytest.raises(ValueError, match="solution"):
        simulate(reference_cycle(1).iloc[:100], DpReplayStrategy(solution=solution), other)
    with pytest.raises(TypeError, match="solution"):
        simulate(reference_cycle(1).iloc[:100], DpReplayStrategy(solution=None), plant)


def test_unreachable_terminal_soc_raises(plant):
    problem = _tiny_problem()
    with pytest.raises(ValueError, match="soc_end"):
        solve_dp(problem, plant, 0.5, 0.54, DpGrid(dt_s=0.05, soc_substep_s=0.05))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt_s": 0.0}, "dt_s"),
        ({"n_soc": 4}, "n_soc"),
        ({"n_controls": 1}, "n_controls"),
        ({"soc_half_width": 0.0}, "soc_half_width"),
        ({"terminal_penalty_g": -1.0}, "terminal_penalty_g"),
        ({"nox_weight": -1.0}, "nox_weight"),
        ({"ice_rate_max_Nm_s": 0.0}, "ice_rate_max_Nm_s"),
        ({"soc_substep_s": 1.0}, "soc_substep_s"),
    ],
)
def test_bad_grid_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DpGrid(**kwargs)


def test_bad_problem_and_start_name_the_parameter(plant):
    problem = _tiny_problem()
    with pytest.raises(ValueError, match="soc_start"):
        solve_dp(problem, plant, 0.9)
    with pytest.raises(ValueError, match="dt_s"):
        solve_dp(problem, plant, 0.5, grid=DpGrid(dt_s=0.055, soc_substep_s=0.055))
    with pytest.raises(ValueError, match="torque_demand_Nm"):
        DpProblem(0.01, np.full(5, 150.0), np.zeros(4), np.zeros(5), 25.0, 630.0)
    with pytest.raises(ValueError, match="speed_rad_s"):
        DpProblem(0.01, np.zeros(5), np.zeros(5), np.zeros(5), 25.0, 630.0)
    table = pd.DataFrame({"speed_rad_s": [150.0]})
    with pytest.raises(ValueError, match="table"):
        dp_problem_from_run(table, plant)


@pytest.mark.slow
def test_emission_weights_trade_fuel_for_nox(plant, ecms_run):
    problem = dp_problem_from_run(ecms_run.table.iloc[:2000], plant)
    fuel_only = solve_dp(problem, plant, 0.5)
    weighted = solve_dp(problem, plant, 0.5, grid=DpGrid(nox_weight=20.0))
    nox = [
        float(np.sum(plant.engine.emission_rates(problem.speed_rad_s, s.sample_torque_ice_Nm())[
            "nox_g_s"]) * 0.01)
        for s in (fuel_only, weighted)
    ]  # fmt: skip
    assert weighted.fuel_g >= fuel_only.fuel_g - 1e-9 and nox[1] < nox[0]
    assert weighted.cost_g > weighted.fuel_g
