"""Sampling helpers: gaps and rest trimming keep every loaded sample and the rests' ends."""

import numpy as np
import pandas as pd
import pytest

from nrmm.signals import trim_rests


def _pulse_test(dt=1.0, rest_s=1200.0, pulse_s=10.0, pulses=3):
    """Rest, then ``pulses`` discharge pulses each followed by ``rest_s`` of rest."""
    current = [np.zeros(int(10 / dt))]
    for k in range(pulses):
        current += [np.full(int(pulse_s / dt), -1.0 - k), np.zeros(int(rest_s / dt))]
    i = np.concatenate(current)
    t = dt * np.arange(len(i))
    table = pd.DataFrame({"time_s": t, "current_A": i, "voltage_V": 3.6 + 0.01 * i})
    table["soc"] = 0.9 + np.cumsum(i) * dt / 3600.0 / 3.0
    table.attrs["source"] = "pulses.csv"
    return table


def test_trim_rests_keeps_every_loaded_sample_and_each_rests_ends():
    table = _pulse_test()
    pieces = trim_rests(table, keep_after_s=300.0, keep_before_s=10.0)
    kept = pd.concat(pieces)
    loaded = table[table["current_A"] != 0.0]
    assert set(loaded["time_s"]) <= set(kept["time_s"])
    # per pulse: 10 s of rest before, the pulse, 300 s after; then the final rest's last 10 s
    assert len(pieces) == 4
    assert pieces[-1]["time_s"].iloc[-1] == table["time_s"].iloc[-1]
    assert np.all(pieces[-1]["current_A"] == 0.0)
    assert pieces[-1]["time_s"].iloc[-1] - pieces[-1]["time_s"].iloc[0] == 10.0
    for piece in pieces[:-1]:
        span = piece["time_s"].iloc[-1] - piece["time_s"].iloc[0]
        assert 10.0 + 300.0 + 10.0 - 1.0 <= span <= 10.0 + 300.0 + 10.0 + 1.0  # ± one sample
        assert np.all(np.diff(piece["time_s"]) == 1.0)  # each piece contiguous
        assert piece.attrs["source"] == "pulses.csv"
    # the soc column continues: each piece starts where the original was at that time
    start = pieces[1]["time_s"].iloc[0]
    assert pieces[1]["soc"].iloc[0] == table.loc[table["time_s"] == start, "soc"].item()


def test_trim_rests_leaves_short_rests_alone():
    table = _pulse_test(rest_s=200.0)
    (piece,) = trim_rests(table, keep_after_s=300.0, keep_before_s=10.0)
    pd.testing.assert_frame_equal(piece, table)


def test_trim_rests_refuses_a_non_positive_duration():
    with pytest.raises(ValueError, match="keep_after_s"):
        trim_rests(_pulse_test(), keep_after_s=0.0)
