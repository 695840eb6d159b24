"""The hybrid-rule strategy in the 10 ms loop, its operating line, and the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from nrmm.control import HybridRuleStrategy
from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.control.strategies.rule import RuleSupervisorParameters, rule_demands
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.simulation import simulate

from .test_slave_mpc import FailingSolver
from .timing_checks import assert_step_times_consistent


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.fixture(scope="module")
def run(plant):
    strategy = HybridRuleStrategy()
    return strategy, simulate(reference_cycle(1), strategy, plant)


@pytest.mark.slow
def test_hybrid_rule_runs_the_reference_cycle_within_limits(run):
    _, result = run
    s = result.summary
    assert s["strategy"] == "hybrid-rule" and not s["stalled"]
    assert s["fallback_count"] == 0 and s["controller_steps"] == len(result.table)
    assert_step_times_consistent(s)
    assert s["time_current_outside_s"] == 0.0
    # downspeeding: the rule follows the engine's optimal line, 0-200 rpm above ω_min at the
    # cycle's powers; without load prediction a load step takes the speed below ω_min (a soft
    # constraint of the slave) for a few seconds per cycle, never by more than 5 %
    lowest = result.table["speed_rad_s"].min()
    assert lowest >= 0.95 * ParallelHybridPlant().config.shaft.speed_min_rad_s, lowest
    assert s["time_speed_below_min_s"] < 0.15 * s["duration_s"]
    assert 0.02 < s["eec_share"] < 0.6 and abs(s["delta_soc"]) < 0.02
    rates = np.diff(result.table["torque_ice_set_Nm"].to_numpy()) / 0.01
    assert rates.max() <= 1500.0 + 1e-6  # phlegmatisation, relaxed limit at most


@pytest.mark.slow
def test_injected_failures_are_counted_in_the_summary(plant):
    cycle = reference_cycle(1).iloc[:1500]
    strategy = HybridRuleStrategy(slave_solver=FailingSolver(fail_on=range(100, 110)))
    s = simulate(cycle, strategy, plant).summary
    assert s["fallback_count"] == 10 and not s["stalled"]
    assert s["qp_backend"] == "daqp+faults"


def test_operating_line_is_near_optimal_and_monotone(plant):
    engine = plant.engine
    line = OperatingLine.from_engine(engine, 104.72, 209.44, fuel_tolerance=0.02)
    assert np.all(np.diff(line.speed_rad_s) >= 0)
    w = np.linspace(104.72, 209.44, 2001)
    for p in (30e3, 80e3, 150e3):
        t = p / w
        fuel = np.where(t <= engine.max_torque_Nm(w), engine.fuel_rate_g_s(w, t), np.inf)
        w_line = line.speed(p)
        assert engine.fuel_rate_g_s(w_line, p / w_line) <= fuel.min() * 1.10


def test_rule_demands_split_the_load_as_eq_4_13(plant):
    line = OperatingLine.from_engine(plant.engine, 104.72, 209.44)
    limits = SlaveLimits(104.72, 209.44, -300.0, 1400.0, -900.0, 900.0, "map")
    params = RuleSupervisorParameters()
    w, t_ice, t_isg = rule_demands(line, params, 215e3, 60e3, 90e3, 0.5, None, limits, 209.44)
    assert t_ice + t_isg == pytest.approx(90e3 / w)
    assert t_ice == pytest.approx(60e3 / w)
    # a predicted peak raises the speed demand, not the engine power
    w_lp, t_ice_lp, _ = rule_demands(line, params, 215e3, 60e3, 90e3, 0.5, 200e3, limits, 209.44)
    assert w_lp >= w and t_ice_lp == pytest.approx(60e3 / w_lp)
    # the ISG window is respected, the engine takes the rest
    w, t_ice, t_isg = rule_demands(line, params, 215e3, 20e3, 200e3, 0.5, None, limits, 209.44)
    assert t_isg == 900.0 and t_ice == pytest.approx(200e3 / w - 900.0)


def test_hybrid_rule_needs_the_hybrid_plant():
    with pytest.raises(ValueError, match="needs a ParallelHybridPlant, got ConventionalPlant"):
        simulate(reference_cycle(1).iloc[:100], HybridRuleStrategy(), ConventionalPlant())


@pytest.mark.slow
def test_cli_simulate_hybrid_rule_reports_step_times(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "nrmm.cli.main",
            "simulate",
            "--cycle",
            "reference-2",
            "--strategy",
            "hybrid-rule",
            "--out",
            str(tmp_path / "r"),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    payload = json.loads(out.stdout.strip().splitlines()[-1])
    assert payload["ok"] and payload["strategy"] == "hybrid-rule"
    assert payload["fallback_count"] == 0
    assert_step_times_consistent(payload)
    assert "controller step p50" in out.stdout
    assert (tmp_path / "r" / "summary.json").exists()
