"""A battery power request beyond the pack is flagged: V0²/(4R) discharging, the voltage limit
charging (analytic maxima of a V0/R source)."""

import pytest

from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.pack import CellTables, EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import PowertrainConfig

# a deliberately weak cell (0.5 Ω) so that the ISG can ask for more than the pack can give
WEAK = CellTables(
    soc=(0.0, 1.0),
    ocv_V=(3.3, 3.3),
    resistance_soc=(0.0, 1.0),
    resistance_temperature_degC=(0.0, 40.0),
    resistance_ohm=((0.5, 0.5), (0.5, 0.5)),
    source="test",
)


@pytest.fixture(scope="module")
def plant():
    config = PowertrainConfig()
    return ParallelHybridPlant(config, pack=EquivalentCircuitPack(config.battery, WEAK))


def _isg_torque_for_power(plant, w, power_W):
    """The ISG torque whose DC power at ``w`` is ``power_W`` (bisection; monotone in torque)."""
    lo, hi = -3000.0, 3000.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if plant.isg.electrical_power_scalar(w, mid) < power_W:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _step_with_isg_power(plant, power_W):
    state = plant.initial_state(150.0)
    t_isg = _isg_torque_for_power(plant, 150.0, power_W)
    state = state._replace(torque_isg_Nm=t_isg)
    return plant.step(state, 200.0, t_isg, 30e3)


def test_discharge_beyond_v0_squared_over_4r_is_flagged(plant):
    pack_state = PackState(*plant.pack.initial_state())
    v0 = plant.pack.open_circuit_voltage_V(pack_state)
    r = plant.pack.resistance_ohm(pack_state)
    p_max = v0 * v0 / (4.0 * r)  # the maximum power of a V0/R source
    assert p_max < 50e3  # within the ISG's reach
    below, current_below, *_ = _step_with_isg_power(plant, 0.98 * p_max)
    above, current_above, voltage_above, *_ = _step_with_isg_power(plant, 1.02 * p_max)
    assert not below.battery_power_limited
    assert above.battery_power_limited
    assert current_above == pytest.approx(-v0 / (2.0 * r))  # the current at maximum power
    assert -current_above * voltage_above == pytest.approx(p_max)
    assert current_below > current_above


def test_charge_beyond_the_voltage_limit_is_flagged(plant):
    pack_state = PackState(*plant.pack.initial_state())
    v0 = plant.pack.open_circuit_voltage_V(pack_state)
    r = plant.pack.resistance_ohm(pack_state)
    v_max = plant.config.battery.voltage_max_V
    p_charge_max = v_max * (v_max - v0) / r  # charging power at which V reaches V_max
    below, *_ = _step_with_isg_power(plant, -0.98 * p_charge_max)
    above, current, voltage, *_ = _step_with_isg_power(plant, -1.02 * p_charge_max)
    assert not below.battery_power_limited
    assert above.battery_power_limited and current > 0 and voltage > v_max


@pytest.mark.slow  # builds the default plant's maps
def test_the_default_pack_is_not_flagged_in_normal_operation():
    plant = ParallelHybridPlant()
    state, *_ = _step_with_isg_power(plant, 60e3)
    assert not state.battery_power_limited
