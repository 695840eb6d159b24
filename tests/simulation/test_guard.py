"""The guard around a strategy: bad observations replaced by what the physics says, failures
caught with the rule and the safe torque, set-points always finite."""

import math

import numpy as np
import pandas as pd
import pytest

from nrmm.control.base import CycleInput, Observation, RunConfigurationError, Strategy
from nrmm.control.flags import StepFlag
from nrmm.control.guard import GuardedController
from nrmm.powertrain import ConventionalPlant
from nrmm.simulation import ConventionalStrategy, FaultEpisodes, FaultPlan, simulate


@pytest.fixture(scope="module")
def plant():
    return ConventionalPlant()


def _ramp_cycle(seconds=6.0, accelerator=0.8):
    t = np.arange(round(seconds / 0.01)) * 0.01
    load = 40e3 + 100e3 * np.clip(t - 1.0, 0.0, 2.0) / 2.0  # 40 kW, ramp to 140 kW, hold
    return pd.DataFrame({"time_s": t, "load_power_W": load, "accelerator": accelerator})


class Recording(Strategy):
    """The governor, recording what it is shown; raising or returning NaN on chosen steps."""

    name = "recording"

    def __init__(self, raise_on=(), nan_on=(), error=RuntimeError):
        self.inner = ConventionalStrategy()
        self.raise_on, self.nan_on, self.error = set(raise_on), set(nan_on), error

    def reset(self, plant, first):
        self.seen, self.k = [], 0
        return self.inner.reset(plant, first)

    def step(self, obs):
        self.seen.append(obs)
        k, self.k = self.k, self.k + 1
        if k in self.raise_on:
            raise self.error("controller fault")
        if k in self.nan_on:
            return math.nan, 0.0
        return self.inner.step(obs)


def test_a_non_finite_speed_is_replaced_by_the_shaft_model(plant):
    guard = GuardedController(Recording())
    w0 = guard.reset(plant, CycleInput(0.0, 50e3, 0.8, math.nan))
    nan = math.nan
    obs0 = Observation(0.0, w0, 400.0, 0.0, 50e3, 0.8, nan, nan, nan, 0.0, nan, nan)
    guard.step(obs0)
    _, _, flags, _ = guard.step(obs0._replace(time_s=0.01, speed_rad_s=math.inf))
    theta = plant.config.shaft.inertia_kg_m2
    expected = w0 + 0.01 / theta * (400.0 - 50e3 / w0)  # eq. 4.4 from the last good sample
    assert guard.strategy.seen[-1].speed_rad_s == pytest.approx(expected, rel=1e-12)
    assert flags & StepFlag.OBSERVATION_NONFINITE


def test_a_clean_run_raises_no_flag_even_with_a_constant_load(plant):
    result = simulate(_ramp_cycle(), ConventionalStrategy(), plant)
    assert not result.table["step_flags"].any()
    assert (result.table["fallback_level"] == 0).all()


def test_a_frozen_load_is_flagged_and_replaced_by_the_shaft_balance(plant):
    cycle = _ramp_cycle()
    plan = FaultPlan(
        seed=3, observation_frozen=FaultEpisodes(6000.0, 0.5), signals=("load_power_W",)
    )
    strategy = Recording()
    result = simulate(cycle, strategy, plant, faults=plan)
    table = result.table
    flagged = (table["step_flags"].to_numpy() & StepFlag.OBSERVATION_FROZEN) != 0
    injected = (table["faults_injected"].to_numpy() & (1 << 3)) != 0
    assert flagged.any() and not (flagged & ~injected).any()  # no false alarm
    true_load = cycle["load_power_W"].to_numpy()
    seen = np.array([o.load_power_W for o in strategy.seen])
    k = np.flatnonzero(flagged)
    # the balance gives the load of the step before, exactly on this plant (eq. 4.4)
    np.testing.assert_allclose(seen[k], true_load[k - 1], rtol=1e-6)
    # a frozen load on the flat part agrees with the balance and needs no flag
    assert not flagged[table["time_s"].to_numpy() > 3.1].any()


def test_a_failing_controller_is_taken_over_by_the_rule_bumplessly(plant):
    strategy = Recording(raise_on=range(200, 260), nan_on=range(300, 310))
    table = simulate(_ramp_cycle(), strategy, plant).table
    level = table["fallback_level"].to_numpy()
    assert set(np.flatnonzero(level == 2)) == set(range(200, 260)) | set(range(300, 310))
    flags = table["step_flags"].to_numpy()
    assert np.all(flags[200:260] & StepFlag.CONTROLLER_ERROR)
    torque = table["torque_ice_set_Nm"].to_numpy()
    assert abs(torque[200] - torque[199]) < 20.0  # the governor starts at the last set-point
    assert not table["stalled"].any()
    assert np.isfinite(table[["torque_ice_set_Nm", "torque_isg_set_Nm"]].to_numpy()).all()


def test_without_a_rule_the_safe_torque_carries_the_load(plant):
    # no accelerator column: no governor, so a failing controller leaves the safe torque
    cycle = _ramp_cycle().drop(columns="accelerator")

    class Fixed(Strategy):
        name = "fixed"

        def reset(self, plant, first):
            return 150.0

        def step(self, obs):
            if 100 <= round(obs.time_s / 0.01) < 150:
                raise ArithmeticError("controller fault")
            return obs.load_power_W / obs.speed_rad_s, 0.0

    table = simulate(cycle, Fixed(), plant).table
    part = table.iloc[100:150]
    assert (part["fallback_level"] == 3).all()
    expected = part["load_power_W"] / part["speed_rad_s"]  # the load torque, within the limits
    np.testing.assert_allclose(part["torque_ice_set_Nm"], expected, rtol=1e-12)


def test_a_run_configuration_error_still_stops_the_run(plant):
    strategy = Recording(raise_on={5}, error=RunConfigurationError)
    with pytest.raises(RunConfigurationError, match="controller fault"):
        simulate(_ramp_cycle(1.0), strategy, plant)
