"""Faults injected into the closed loop: each one flagged, absorbed by a fallback, never a NaN
at the plant, never a crash (hypothesis over random fault plans)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nrmm.control import make_strategy
from nrmm.control.flags import StepFlag
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import FaultEpisodes, FaultPlan, simulate
from nrmm.simulation.faults import FAULT_KINDS, OBSERVED_SIGNALS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.fixture(scope="module")
def cycle():
    return reference_cycle(1).iloc[:2000]  # 20 s of the first reference cycle


def _bits(table, kind):
    return (table["faults_injected"].to_numpy() & (1 << FAULT_KINDS.index(kind))) != 0


def _flag(table, flag):
    return (table["step_flags"].to_numpy() & flag) != 0


def _strategy(name):
    # the master on a persistence forecast: the cycle detection needs minutes to lock on
    return (
        make_strategy(name, forecaster="persistence")
        if name == "hybrid-mpc"
        else make_strategy(name)
    )


def _run(plant, cycle, name, **episodes):
    plan = FaultPlan(seed=11, **{k: FaultEpisodes(*v) for k, v in episodes.items()})
    result = simulate(cycle, _strategy(name), plant, faults=plan)
    assert not result.summary["stalled"]
    assert result.summary["nonfinite_setpoints"] == 0
    return result.table


@pytest.mark.parametrize("kind", ["qp_failure", "qp_exception"])
def test_every_step_of_a_qp_fault_uses_the_shifted_plan(plant, cycle, kind):
    table = _run(plant, cycle, "hybrid-rule", **{kind: (900.0, 0.2)})
    injected = _bits(table, kind)
    assert injected.sum() > 50
    slave = _flag(table, StepFlag.SLAVE_FALLBACK)
    assert np.array_equal(slave, injected)  # the slave solves every step
    assert (table["fallback_level"].to_numpy()[injected] == 1).all()


def test_master_qp_faults_fall_back_to_the_shifted_master_plan(plant, cycle):
    table = _run(plant, cycle.iloc[:1000], "hybrid-mpc", qp_failure=(1800.0, 0.3))
    injected = _bits(table, "qp_failure")
    master_steps = np.arange(len(table)) % 25 == 0
    failed_master = injected & master_steps
    assert failed_master.any()
    master = _flag(table, StepFlag.MASTER_FALLBACK)
    # the fallback plan holds for the 25 samples after a failed master step
    held = np.zeros(len(table), dtype=bool)
    for k in np.flatnonzero(failed_master):
        held[k : k + 25] = True
    assert np.array_equal(master, held)


def test_non_finite_observations_are_all_caught(plant, cycle):
    table = _run(plant, cycle, "ecms", observation_nonfinite=(900.0, 0.1))
    injected = _bits(table, "observation_nonfinite")
    assert injected.sum() > 50
    assert np.array_equal(_flag(table, StepFlag.OBSERVATION_NONFINITE), injected)


def test_frozen_observations_are_flagged_only_while_frozen(plant, cycle):
    table = _run(plant, cycle, "ecms", observation_frozen=(600.0, 1.0))
    injected = _bits(table, "observation_frozen")
    flagged = _flag(table, StepFlag.OBSERVATION_FROZEN)
    assert flagged.sum() > 0.3 * injected.sum()
    assert not (flagged & ~injected).any()


def test_forecast_faults_are_flagged_and_the_master_plans_on(plant, cycle):
    cycle = cycle.iloc[:1000]
    table = _run(plant, cycle, "hybrid-mpc", forecast_failure=(1200.0, 1.0))
    injected = _bits(table, "forecast_failure")
    failed = _flag(table, StepFlag.FORECAST_FAILED)
    master_steps = np.arange(len(table)) % 25 == 0
    assert np.array_equal(failed & master_steps, injected & master_steps)
    assert (_flag(table, StepFlag.MASTER_FALLBACK) >= failed).all()
    stale = _run(plant, cycle, "hybrid-mpc", forecast_stale=(2400.0, 2.0))
    injected = _bits(stale, "forecast_stale")
    flagged = _flag(stale, StepFlag.FORECAST_STALE)
    assert flagged.sum() > 0.5 * injected.sum()
    # flagged only during an episode or within the master interval after it
    after = np.convolve(injected, np.ones(26), mode="full")[: len(injected)] > 0
    assert not (flagged & ~after).any()


def test_a_derated_isg_is_compensated_by_the_engine(plant, cycle):
    table = _run(plant, cycle, "ecms", plant_limit=(600.0, 2.0))
    injected = _bits(table, "plant_limit")
    compensated = _flag(table, StepFlag.LIMIT_COMPENSATED)
    assert compensated.sum() > 0.9 * injected.sum()
    # the guard learns the limit from the step before: it may compensate one step after
    in_or_after = injected | np.concatenate([[False], injected[:-1]])
    assert not (compensated & ~in_or_after).any()
    applied = table["torque_isg_set_Nm"].to_numpy()
    assert np.all(np.abs(applied[injected]) < 1e-9)  # the derating of the plan: to zero


episodes = st.tuples(st.floats(0.0, 3000.0), st.floats(0.0, 2.0))


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**16),
    kinds=st.fixed_dictionaries({k: episodes for k in FAULT_KINDS}),
    signals=st.lists(st.sampled_from(OBSERVED_SIGNALS), min_size=1, unique=True),
    factor=st.floats(0.0, 1.0),
    name=st.sampled_from(["hybrid-mpc", "ecms", "hybrid-rule"]),
)
def test_no_fault_plan_crashes_the_loop_or_puts_a_nan_on_the_plant(
    plant, seed, kinds, signals, factor, name
):
    plan = FaultPlan(
        seed=seed,
        **{k: FaultEpisodes(*v) for k, v in kinds.items()},
        signals=tuple(signals),
        plant_limit_factor=factor,
    )
    cycle = reference_cycle(2).iloc[:400]
    result = simulate(cycle, _strategy(name), plant, faults=plan)
    table = result.table
    assert len(table) == 400
    applied = table[["torque_ice_set_Nm", "torque_isg_set_Nm"]].to_numpy()
    assert np.isfinite(applied).all()
    assert result.summary["nonfinite_setpoints"] == 0
    schedule = plan.schedule(400, 0.01)
    for kind in FAULT_KINDS:
        assert result.summary[f"injected_steps_{kind}"] == int(schedule.active[kind].sum())
