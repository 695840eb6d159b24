"""Structured constraints (eq. 4.24-4.32) and the phlegmatisation switch (section 5.2.3)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.control.mpc.constraints import (
    LimitComponents,
    LimitMeasurement,
    Phlegmatisation,
    SlaveConstraintParameters,
    _structured_limits,
    driver_min_speed_rad_s,
    phlegmatisation_rate_Nm_s,
    phlegmatisation_step,
    structured_limits,
)
from tests.conftest import ecm_plant


@pytest.fixture(scope="module")
def plant():
    return ecm_plant()  # controller algebra against the closed-form pack


def _limits(plant, **kw):
    c = plant.config
    args = dict(
        speed_rad_s=140.0,
        speed_demand_rad_s=140.0,
        load_power_W=60e3,
        accelerator=0.3,
        soc=0.5,
        voltage_V=630.0,
        battery_degC=25.0,
        isg_degC=40.0,
    )
    args.update(kw)
    components = LimitComponents(
        plant.engine, plant.isg, plant.pack, c.battery, c.shaft, SlaveConstraintParameters()
    )
    return structured_limits(components, LimitMeasurement(**args))


def test_phlegmatisation_relaxes_after_exactly_15_active_samples():
    p = SlaveConstraintParameters()
    state = Phlegmatisation()
    rates = []
    for _ in range(20):
        rate = phlegmatisation_rate_Nm_s(state, p)
        rates.append(rate)
        state = phlegmatisation_step(state, rate * 0.01, 0.01, p)  # increment at the limit
    assert rates[:15] == [500.0] * 15
    assert rates[15:] == [1500.0] * 5
    # one sample below the base limit ends the relaxation
    state = phlegmatisation_step(state, 4.0, 0.01, p)
    assert phlegmatisation_rate_Nm_s(state, p) == 500.0
    # 14 active samples are not enough
    state = Phlegmatisation()
    for _ in range(14):
        state = phlegmatisation_step(state, 5.0, 0.01, p)
    assert phlegmatisation_rate_Nm_s(state, p) == 500.0


def test_driver_minimum_speed_eq_4_24():
    p = SlaveConstraintParameters()
    w_min = 1000 * 3.141592653589793 / 30
    assert driver_min_speed_rad_s(0.3, w_min, p) == w_min
    assert driver_min_speed_rad_s(1.0, w_min, p) == pytest.approx(1250 * 3.141592653589793 / 30)
    assert driver_min_speed_rad_s(float("nan"), w_min, p) == w_min


def test_isg_window_inside_the_map_and_soc_derating(plant):
    lim = _limits(plant)
    t_map = plant.isg.max_torque_scalar(140.0, 630.0)
    assert -t_map <= lim.isg_min_Nm < 0 < lim.isg_max_Nm <= t_map
    empty = _limits(plant, soc=0.2)  # at SoC_min: no motoring (discharge)
    assert empty.isg_max_Nm == 0.0 and empty.isg_min_Nm < 0
    full = _limits(plant, soc=0.8)  # at SoC_max: no generating (charge)
    assert full.isg_min_Nm == 0.0 and full.isg_max_Nm > 0
    hot = _limits(plant, isg_degC=150.0)
    assert hot.isg_max_Nm == 0.0 == hot.isg_min_Nm


def test_current_limit_binds_at_low_speed_in_the_window(plant):
    # at 1000 rpm the 120 kW map torque needs more than 200 A at 630 V: the current limit binds
    w = 104.72
    lim = _limits(plant, speed_rad_s=w, speed_demand_rad_s=w)
    assert lim.isg_binding == "current/voltage"
    v0 = plant.pack.open_circuit_voltage_V(plant.pack.initial_state())
    r = plant.pack.voltage_V(plant.pack.initial_state(), 1.0) - v0
    p_el = 200.0 * (v0 - 200.0 * r)  # DC power at I = -200 A
    eta = plant.isg.efficiency_map.scalar(w, lim.isg_max_Nm)
    assert lim.isg_max_Nm == pytest.approx(p_el * eta / w, rel=1e-3)


def test_ice_window_coupled_to_the_load_eq_4_25_4_26(plant):
    lim = _limits(plant, load_power_W=200e3, speed_rad_s=110.0, speed_demand_rad_s=110.0)
    t_min, t_max = plant.engine.torque_limits_scalar(110.0)
    assert lim.ice_min_Nm == pytest.approx(min(200e3 / 110.0 - lim.isg_max_Nm, t_max))
    assert lim.ice_max_Nm == t_max
    regen = _limits(plant, load_power_W=-150e3)
    assert regen.ice_max_Nm == pytest.approx(max(-150e3 / 140.0 - regen.isg_min_Nm, t_min))
    assert regen.ice_min_Nm <= regen.ice_max_Nm


def test_parameters_validate():
    with pytest.raises(ValueError, match="relax_after_samples: expected an integer >= 1, got 0"):
        SlaveConstraintParameters(relax_after_samples=0)
    with pytest.raises(ValueError, match="ice_rate_relaxed_Nm_s >= ice_rate_max_Nm_s"):
        SlaveConstraintParameters(ice_rate_relaxed_Nm_s=100.0)


@settings(max_examples=300, deadline=None)
@given(
    speed=st.floats(0.0, 260.0),
    speed_demand=st.floats(0.0, 260.0),
    load=st.floats(-150e3, 300e3),
    accelerator=st.one_of(st.floats(0.0, 1.0), st.just(float("nan"))),
    soc=st.floats(0.0, 1.0),
    voltage=st.floats(400.0, 800.0),
    battery_degC=st.floats(-20.0, 60.0),
    isg_degC=st.floats(0.0, 170.0),
)
def test_the_compiled_limits_equal_the_python_definition(
    plant, speed, speed_demand, load, accelerator, soc, voltage, battery_degC, isg_degC
):
    """On the series-resistance pack the compiled path gives the Python definition's window
    and binding name exactly (the same operations in the same order), over states that reach
    every derating band, the battery limits and the map edges."""
    c = plant.config
    components = LimitComponents(
        plant.engine, plant.isg, plant.pack, c.battery, c.shaft, SlaveConstraintParameters()
    )
    assert components.compiled_ is not None
    m = LimitMeasurement(
        speed, speed_demand, load, accelerator, soc, voltage, battery_degC, isg_degC
    )
    assert structured_limits(components, m) == _structured_limits(components, m)
