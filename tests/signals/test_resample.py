import numpy as np
import pandas as pd
import pytest

from nrmm.signals import resample_uniform, select_segment, split_at_gaps
from nrmm.signals.timing import sampling_summary


def _jittered_table(seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.09, 0.11, 500))
    return pd.DataFrame(
        {
            "time_s": t,
            "current_A": rng.uniform(-10, 5, t.size),
            "voltage_V": 3.0 + 0.1 * t,
            "temperature_degC": 25.0 + 0.0 * t,
        }
    )


def test_resampling_conserves_charge_and_interpolates_linear_signals_exactly():
    table = _jittered_table()
    out = resample_uniform(table, 0.1)
    assert sampling_summary(out)["uniform"]
    t, i = table.time_s.to_numpy(), table.current_A.to_numpy()
    charge_in = np.sum(i[1:] * np.diff(t))  # zero-order hold over (t[k-1], t[k]]
    charge_out = np.sum(out.current_A.to_numpy()[1:] * 0.1)
    covered = out.time_s.iloc[-1] - out.time_s.iloc[0]
    tail = np.sum(i[1:][t[1:] > t[0] + covered] * np.diff(t)[t[1:] > t[0] + covered])
    assert charge_out == pytest.approx(charge_in - tail, abs=0.11 * 10)  # up to one partial sample
    assert out.voltage_V.to_numpy() == pytest.approx(3.0 + 0.1 * out.time_s.to_numpy())


def test_constant_current_stays_constant():
    table = _jittered_table().assign(current_A=-2.5)
    assert resample_uniform(table, 0.05).current_A.to_numpy() == pytest.approx(-2.5)


def test_resampling_refuses_to_bridge_a_gap():
    table = _jittered_table()
    table.loc[250:, "time_s"] += 3600.0
    with pytest.raises(ValueError, match="exceeds max_gap_s=1"):
        resample_uniform(table, 0.1, max_gap_s=1.0)
    parts = split_at_gaps(table, max_gap_s=1.0)
    assert [len(p) for p in parts] == [250, 250]


def test_bad_interval_is_refused():
    with pytest.raises(ValueError, match="dt_s: expected a positive"):
        resample_uniform(_jittered_table(), 0.0)


def test_select_segment_bounds():
    table = _jittered_table()
    part = select_segment(table, 10.0, 20.0)
    assert part.time_s.min() >= 10.0 and part.time_s.max() < 20.0
    with pytest.raises(ValueError, match="fewer than 2 samples"):
        select_segment(table, 1e6)
