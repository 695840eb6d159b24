"""Load forecasters: the protocol and its two reference implementations."""

import numpy as np
import pandas as pd
import pytest

from nrmm.control.forecast.base import KnownCycleForecaster, LoadForecaster, PersistenceForecaster


def _cycle() -> pd.DataFrame:
    t = np.arange(0.0, 10.0, 0.01)
    return pd.DataFrame({"time_s": t, "load_power_W": 1000.0 * t})


def test_both_satisfy_protocol():
    assert isinstance(PersistenceForecaster(), LoadForecaster)
    assert isinstance(KnownCycleForecaster(_cycle()), LoadForecaster)


def test_persistence_holds_last_value():
    f = PersistenceForecaster()
    np.testing.assert_array_equal(f.forecast(np.array([0.0, 5.0])), [0.0, 0.0])
    f.update(0.0, 3.0)
    f.update(0.01, 7.0)
    np.testing.assert_array_equal(f.forecast(np.array([0.0, 1.0, 50.0])), [7.0, 7.0, 7.0])
    f.reset()
    assert f.forecast(np.array([1.0]))[0] == 0.0


def test_known_cycle_returns_future_of_table():
    f = KnownCycleForecaster(_cycle())
    f.update(2.0, 2000.0)
    np.testing.assert_allclose(f.forecast(np.array([0.0, 0.5, 3.25])), [2000.0, 2500.0, 5250.0])
    # past the end: last value held
    assert f.forecast(np.array([100.0]))[0] == pytest.approx(9990.0)


def test_known_cycle_periodic_wraps():
    f = KnownCycleForecaster(_cycle(), periodic=True)
    f.update(9.0, 9000.0)
    # period 10 s: 9 + 1.5 = 10.5 -> 0.5 s into the next cycle
    assert f.forecast(np.array([1.5]))[0] == pytest.approx(500.0)


def test_bad_input_refused():
    with pytest.raises(ValueError, match="load_power_W"):
        KnownCycleForecaster(pd.DataFrame({"time_s": [0.0, 1.0]}))
    with pytest.raises(ValueError, match="offsets"):
        PersistenceForecaster().forecast(np.array([-1.0]))
