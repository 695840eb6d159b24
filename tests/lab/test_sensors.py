import numpy as np
import pandas as pd
import pytest

from nrmm.lab import SensorModel
from nrmm.lab.sensors import IDEAL_SENSORS, apply_sensors


def _frame(n=20000):
    t = 0.01 * np.arange(n)
    return pd.DataFrame(
        {
            "time_s": t,
            "current_A": np.full(n, 10.0),
            "voltage_V": np.full(n, 3.3),
            "temperature_degC": np.where(t >= 1.0, 30.0, 25.0),
        }
    )


def test_ideal_sensors_change_nothing():
    frame = _frame()
    pd.testing.assert_frame_equal(apply_sensors(frame, IDEAL_SENSORS, seed=0), frame)


@pytest.mark.slow
def test_noise_offset_gain_and_quantisation():
    sensors = SensorModel(
        voltage_noise_V=1e-3,
        voltage_step_V=0.0,
        current_noise_A=0.1,
        current_offset_A=0.05,
        current_gain=0.01,
        temperature_lag_s=0.0,
    )
    out = apply_sensors(_frame(), sensors, seed=2)
    assert out.voltage_V.std() == pytest.approx(1e-3, rel=0.05)
    assert out.current_A.mean() == pytest.approx(10.0 * 1.01 + 0.05, abs=0.005)
    quantised = apply_sensors(_frame(), SensorModel(voltage_step_V=1e-3), seed=2)
    steps = quantised.voltage_V.to_numpy() / 1e-3
    assert steps == pytest.approx(np.round(steps), abs=1e-6)


def test_same_seed_same_noise():
    a = apply_sensors(_frame(), SensorModel(), seed=5)
    b = apply_sensors(_frame(), SensorModel(), seed=5)
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_temperature_lag_is_a_first_order_step_response():
    out = apply_sensors(_frame(), SensorModel(0, 0, 0, 0, 0, temperature_lag_s=5.0), seed=0)
    t = out.time_s.to_numpy()
    after = t >= 1.0
    expected = 30.0 - 5.0 * np.exp(-(t[after] - 0.99) / 5.0)
    assert out.temperature_degC.to_numpy()[after] == pytest.approx(expected, abs=1e-9)


def test_bad_sensor_settings_are_refused():
    with pytest.raises(ValueError, match="voltage_noise_V"):
        SensorModel(voltage_noise_V=-1.0)
    with pytest.raises(ValueError, match="current_gain"):
        SensorModel(current_gain=0.9)
