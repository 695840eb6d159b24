"""Plants: clipping to limits, stall detection, time base checks."""

import pytest

from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant


@pytest.fixture(scope="module")
def plant():
    return ConventionalPlant()


def test_setpoint_is_clipped_to_the_full_load_torque(plant):
    state = plant.initial_state(150.0)
    _, _, _, applied, _ = plant.step(state, 1e5, 0.0, 0.0)
    assert applied == pytest.approx(215e3 / 150.0)
    _, _, _, applied, _ = plant.step(state, -1e5, 0.0, 0.0)
    assert applied == pytest.approx(float(plant.engine.min_torque_Nm(150.0)))


def test_overload_stalls_and_stays_stalled(plant):
    state = plant.initial_state(120.0)
    for _ in range(2000):
        t_max = plant.engine.torque_limits_scalar(max(state.speed_rad_s, 1.0))[1]
        state, *_ = plant.step(state, t_max, 0.0, 300e3)
        if state.stalled:
            break
    assert state.stalled and state.speed_rad_s == 0.0
    again, *_ = plant.step(state, 1000.0, 0.0, 0.0)
    assert again.stalled


def test_conventional_plant_refuses_isg_torque(plant):
    with pytest.raises(ValueError, match="no ISG"):
        plant.step(plant.initial_state(150.0), 0.0, 10.0, 0.0)


def test_initial_speed_must_be_running(plant):
    with pytest.raises(ValueError, match="running engine"):
        plant.initial_state(10.0)


def test_hybrid_isg_torque_is_limited_and_discharges():
    hybrid = ParallelHybridPlant(engine=ConventionalPlant().engine)
    state = hybrid.initial_state(150.0)
    for _ in range(100):
        state, current, voltage, _, applied = hybrid.step(state, 0.0, 1e5, 0.0)
    assert applied == pytest.approx(
        hybrid.isg.max_torque_scalar(state.speed_rad_s, voltage), rel=0.02
    )
    assert current < 0 and state.soc < 0.5
    assert 550 < voltage < 700
