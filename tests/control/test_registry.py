"""make_strategy: every name builds the strategy the hand-written construction builds."""

import numpy as np
import pytest

from nrmm.control import (
    STRATEGY_NAMES,
    ConventionalStrategy,
    DpGrid,
    DpReplayStrategy,
    EcmsParameters,
    EcmsStrategy,
    HybridMpcStrategy,
    HybridRuleStrategy,
    MasterMpcParameters,
    Strategy,
    make_strategy,
    solve_dp,
)
from nrmm.control.forecast.base import KnownCycleForecaster, PersistenceForecaster
from nrmm.control.forecast.cycle_detection import CycleDetector
from nrmm.control.registry import strategy_parameters
from nrmm.control.strategies.dp import dp_problem_from_run
from nrmm.control.strategies.rule import RuleSupervisorParameters
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant, PowertrainConfig
from nrmm.simulation import simulate


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.fixture(scope="module")
def short_cycle():
    return reference_cycle(1).iloc[:1000].reset_index(drop=True)  # the first 10 s


def _same_run(a, b):
    """Two closed-loop runs equal to the last digit in every simulated column."""
    for column in ("speed_rad_s", "torque_ice_Nm", "torque_isg_Nm", "soc", "fuel_g_s"):
        np.testing.assert_array_equal(a.table[column].to_numpy(), b.table[column].to_numpy())


@pytest.mark.parametrize(
    ("name", "cls"),
    [
        ("conventional", ConventionalStrategy),
        ("hybrid-rule", HybridRuleStrategy),
        ("hybrid-mpc", HybridMpcStrategy),
        ("ecms", EcmsStrategy),
    ],
)
def test_each_online_name_builds_its_class(name, cls):
    strategy = make_strategy(name)
    assert type(strategy) is cls and isinstance(strategy, Strategy)
    assert strategy.name == name


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown name 'mpc'") as err:
        make_strategy("mpc")
    for name in STRATEGY_NAMES:
        assert name in str(err.value)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['s_0'\]") as err:
        make_strategy("ecms", s_0=2.4)
    assert "'s0'" in str(err.value) and "'backend'" in str(err.value)
    assert set(strategy_parameters("ecms")) >= {"s0", "kp", "ki_1_s", "ecms", "backend"}


def test_tuning_whole_or_by_field_not_both():
    by_field = make_strategy("hybrid-rule", soc_target=0.55, soc_gain_W=4e5)
    assert by_field.supervisor == RuleSupervisorParameters(soc_target=0.55, soc_gain_W=4e5)
    whole = make_strategy("ecms", ecms=EcmsParameters(s0=2.4))
    assert whole.ecms == make_strategy("ecms", s0=2.4).ecms == EcmsParameters(s0=2.4)
    with pytest.raises(ValueError, match="not both"):
        make_strategy("ecms", ecms=EcmsParameters(), s0=2.4)
    with pytest.raises(ValueError, match=r"ecms\.s0"):  # the dataclass's own validation
        make_strategy("ecms", s0=-1.0)


def test_master_fields_override_table_5_1_of_the_given_config():
    config = PowertrainConfig()
    strategy = make_strategy("hybrid-mpc", q_m=3.0, config=config)
    assert strategy.master == MasterMpcParameters.from_config(config, q_m=3.0)
    assert make_strategy("hybrid-mpc").master is None  # taken from the plant at reset


def test_forecaster_choice(short_cycle):
    assert isinstance(make_strategy("hybrid-mpc").forecaster, CycleDetector)
    assert isinstance(
        make_strategy("hybrid-mpc", forecaster="persistence").forecaster, PersistenceForecaster
    )
    known = make_strategy("hybrid-mpc", forecaster="known", cycle=short_cycle).forecaster
    assert isinstance(known, KnownCycleForecaster)
    mine = PersistenceForecaster()
    assert make_strategy("hybrid-mpc", forecaster=mine).forecaster is mine
    with pytest.raises(ValueError, match="cycle="):
        make_strategy("hybrid-mpc", forecaster="known")
    with pytest.raises(ValueError, match="cycle-detection"):
        make_strategy("hybrid-mpc", forecaster="oracle")


@pytest.mark.slow
def test_registry_run_equals_the_hand_built_run(plant, short_cycle):
    built = simulate(short_cycle, make_strategy("ecms", s0=2.4, kp=10.0), plant)
    by_hand = simulate(short_cycle, EcmsStrategy(ecms=EcmsParameters(s0=2.4, kp=10.0)), plant)
    _same_run(built, by_hand)


@pytest.mark.slow
def test_dp_runs_reference_dp_and_replay_as_the_two_passes_by_hand(plant, short_cycle):
    grid = DpGrid(dt_s=0.5, n_soc=31, n_controls=31)
    replay = make_strategy("dp", plant=plant, cycle=short_cycle, reference="hybrid-rule", grid=grid)
    assert isinstance(replay, DpReplayStrategy)
    reference = simulate(short_cycle, HybridRuleStrategy(), plant)
    by_hand = solve_dp(
        dp_problem_from_run(reference.table, plant),
        plant,
        plant.pack.initial_state().soc,
        grid=grid,
    )
    np.testing.assert_array_equal(replay.solution.torque_ice_Nm, by_hand.torque_ice_Nm)
    assert replay.solution.fuel_g == by_hand.fuel_g
    # a finished reference run is used as given (no second reference run)
    reused = make_strategy("dp", plant=plant, reference_run=reference, grid=grid)
    np.testing.assert_array_equal(reused.solution.torque_ice_Nm, by_hand.torque_ice_Nm)
    _same_run(
        simulate(short_cycle, replay, plant),
        simulate(short_cycle, DpReplayStrategy(solution=by_hand), plant),
    )


def test_dp_needs_a_hybrid_plant_and_a_cycle(plant, short_cycle):
    with pytest.raises(ValueError, match="ParallelHybridPlant"):
        make_strategy("dp", plant=ConventionalPlant(), cycle=short_cycle)
    with pytest.raises(ValueError, match="cycle="):
        make_strategy("dp", plant=plant)
    with pytest.raises(ValueError, match="not both"):
        make_strategy("dp", plant=plant, cycle=short_cycle, grid=DpGrid(), step_s=1.0)
    with pytest.raises(ValueError, match="'dp' itself"):
        make_strategy("dp", plant=plant, cycle=short_cycle, reference="dp")


def test_the_cli_offers_exactly_the_registry_names():
    import argparse

    from nrmm.cli import simulate_cmd
    from nrmm.control.registry import FORECASTERS

    assert simulate_cmd.STRATEGIES == STRATEGY_NAMES
    parser = simulate_cmd.add_parser(argparse.ArgumentParser().add_subparsers())
    forecast = next(a for a in parser._actions if a.dest == "forecast")
    assert tuple(forecast.choices) == FORECASTERS
