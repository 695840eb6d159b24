"""Duty-cycle readers: round trips and clear errors."""

import numpy as np
import pandas as pd
import pytest

from nrmm.cycles import generate_cycle, read_duty_cycle, validate_duty_cycle, write_duty_cycle


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip(tmp_path, suffix):
    table = generate_cycle("y", 20.0, seed=2)
    path = write_duty_cycle(table, tmp_path / f"cycle{suffix}")
    back = read_duty_cycle(path)
    pd.testing.assert_frame_equal(back, table, rtol=1e-8)


def _table(**overrides):
    n = 50
    data = {"time_s": np.arange(n) * 0.01, "load_power_W": np.full(n, 50e3)}
    data.update(overrides)
    return pd.DataFrame(data)


def test_minimal_table_is_accepted():
    out = validate_duty_cycle(_table())
    assert list(out.columns) == ["time_s", "load_power_W"]


@pytest.mark.parametrize(
    ("table", "match"),
    [
        (_table().drop(columns="load_power_W"), "missing column"),
        (_table(time_s=np.arange(50) * 0.1), "uniform steps of 0.01"),
        (_table(load_power_W=["x"] * 50), "'load_power_W' row 0"),
        (_table(accelerator=np.full(50, 1.5)), "'accelerator' row 0"),
        (_table(load_kW=np.zeros(50)), "unknown column"),
        (_table(load_power_W=np.full(50, 1e9)), "expected watts"),
    ],
)
def test_bad_tables_are_refused_with_the_column_named(table, match):
    with pytest.raises(ValueError, match=match):
        validate_duty_cycle(table, source="x.csv")


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="no such"):
        read_duty_cycle(tmp_path / "missing.csv")
    bad = tmp_path / "cycle.txt"
    bad.write_text("time_s,load_power_W\n0,1\n")
    with pytest.raises(ValueError, match=r"\.csv or \.parquet"):
        read_duty_cycle(bad)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="cannot read"):
        read_duty_cycle(empty)
