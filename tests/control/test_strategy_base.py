"""The Strategy base class, the plant protocols and the wiring the slave-driven strategies share."""

import math

import pytest

from nrmm.control import Strategy, make_strategy
from nrmm.control.base import CycleInput, HybridPlant, Observation, Pack, Plant
from nrmm.control.mpc.constraints import (
    LimitComponents,
    LimitMeasurement,
    SlaveConstraintParameters,
    structured_limits,
)
from nrmm.control.mpc.slave import SlaveMpc
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.powertrain import ConventionalPlant, EquivalentCircuitPack, ParallelHybridPlant

HYBRID = ("hybrid-rule", "hybrid-mpc", "ecms")


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


def _observation(speed_rad_s: float, load_W: float = 60e3) -> Observation:
    return Observation(0.0, speed_rad_s, 300.0, 0.0, load_W, 0.3, 0.0, 0.5, 630.0, 0.0, 25.0, 40.0)


def test_the_plants_and_pack_satisfy_the_protocols():
    hybrid, conventional = ParallelHybridPlant(), ConventionalPlant()
    assert isinstance(hybrid, HybridPlant) and isinstance(hybrid, Plant)
    assert isinstance(conventional, Plant) and not isinstance(conventional, HybridPlant)
    pack: Pack = EquivalentCircuitPack(hybrid.config.battery)
    state = pack.initial_state()
    assert pack.voltage_V(state, 10.0) > pack.open_circuit_voltage_V(state)  # charging: V > V_0


def test_duck_typed_controllers_are_strategies():
    class Hold:
        name = "hold"

        def reset(self, plant, first):
            return 140.0

        def step(self, obs):
            return 0.0, 0.0

    class NoStep:
        name = "no-step"

        def reset(self, plant, first):
            return 140.0

    assert isinstance(Hold(), Strategy) and not isinstance(NoStep(), Strategy)
    assert not isinstance(SlaveMpc(), Strategy)  # reset and step, but no strategy name
    with pytest.raises(TypeError):
        Strategy()  # abstract


@pytest.mark.parametrize("name", HYBRID)
def test_hybrid_strategies_share_the_slave_wiring(name):
    assert isinstance(make_strategy(name), SlaveDrivenStrategy)


@pytest.mark.parametrize("name", HYBRID)
def test_hybrid_strategies_refuse_the_conventional_plant(name):
    with pytest.raises(ValueError, match=f"plant: {name} needs a ParallelHybridPlant"):
        make_strategy(name).reset(ConventionalPlant(), CycleInput(0.0, 50e3, 0.3, 0.0))


@pytest.mark.parametrize("name", HYBRID)
def test_stalled_machine_gets_zero_set_points_and_is_counted(plant, name):
    strategy = make_strategy(name)
    w0 = strategy.reset(plant, CycleInput(0.0, 50e3, 0.3, 0.0))
    assert plant.config.shaft.speed_min_rad_s <= w0 <= plant.config.shaft.speed_max_rad_s
    stall = plant.config.engine.stall_speed_rad_s
    for speed in (stall, 0.0, math.nan):
        assert strategy.step(_observation(speed)) == (0.0, 0.0)
    assert strategy.stalled_steps_ == 3 and strategy.step_times_s_ == []
    t_ice, t_isg = strategy.step(_observation(w0))
    assert math.isfinite(t_ice) and math.isfinite(t_isg)
    assert len(strategy.step_times_s_) == 1 and len(strategy.demands_) == 1


def test_limit_measurement_takes_the_observed_fields(plant):
    obs = _observation(150.0, 80e3)
    m = LimitMeasurement.from_observation(obs, 140.0)
    assert m == LimitMeasurement(150.0, 140.0, 80e3, 0.3, 0.5, 630.0, 25.0, 40.0)
    components = LimitComponents.from_plant(plant, SlaveConstraintParameters())
    assert components.pack is plant.pack_model and components.battery is plant.config.battery
    limits = structured_limits(components, m)
    # eq. 4.25/4.26: the ICE window is the load torque at the demanded speed minus the ISG's
    t_min, t_max = plant.engine.torque_limits_scalar(150.0)
    demand = 80e3 / 140.0
    assert limits.ice_min_Nm == pytest.approx(min(max(t_min, demand - limits.isg_max_Nm), t_max))
    assert limits.ice_max_Nm == pytest.approx(max(min(t_max, demand - limits.isg_min_Nm), t_min))
