import pandas as pd
import pytest

from nrmm.signals import read_measurement, write_parquet
from nrmm.signals.io import read_csv_table, read_parquet_table


def test_parquet_round_trip(tmp_path, simple_table):
    path = write_parquet(simple_table, tmp_path / "a.parquet")
    back = read_parquet_table(path)
    pd.testing.assert_frame_equal(back, simple_table)
    assert back.attrs["source"] == str(path)


def test_failed_write_leaves_nothing_behind(tmp_path, simple_table):
    bad = simple_table.assign(voltage_V=simple_table.voltage_V * 1000.0)
    with pytest.raises(ValueError, match="mV"):
        write_parquet(bad, tmp_path / "bad.parquet")
    assert list(tmp_path.iterdir()) == []


def test_existing_file_survives_a_failed_overwrite(tmp_path, simple_table):
    path = write_parquet(simple_table, tmp_path / "a.parquet")
    with pytest.raises(ValueError):
        write_parquet(simple_table.drop(columns="current_A"), path)
    pd.testing.assert_frame_equal(read_parquet_table(path), simple_table)


def test_tester_csv_with_column_map_and_mv_scale(tmp_path, simple_table):
    export = pd.DataFrame(
        {
            "Test_Time(s)": simple_table.time_s,
            "Current(A)": simple_table.current_A,
            "Voltage(mV)": simple_table.voltage_V * 1000.0,
            "Temp(C)": simple_table.temperature_degC,
            "Step": 1,
        }
    )
    path = tmp_path / "export.csv"
    export.to_csv(path, index=False)
    mapping = {
        "Test_Time(s)": "time_s",
        "Current(A)": "current_A",
        "Voltage(mV)": "voltage_V",
        "Temp(C)": "temperature_degC",
    }
    with pytest.raises(ValueError, match=r"export\.csv: column 'voltage_V' row 0: .*mV"):
        read_csv_table(path, column_map=mapping)
    table = read_csv_table(path, column_map=mapping, scale={"voltage_V": 1e-3})
    assert list(table.columns) == ["time_s", "current_A", "voltage_V", "temperature_degC"]
    assert table.voltage_V.to_numpy() == pytest.approx(simple_table.voltage_V.to_numpy())


def test_column_map_naming_an_absent_column(tmp_path, simple_table):
    path = tmp_path / "a.csv"
    simple_table.to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"column_map names column\(s\) \['Volts'\]"):
        read_csv_table(path, column_map={"Volts": "voltage_V"})


def test_dispatch_refuses_unknown_suffix_and_missing_file(tmp_path):
    (tmp_path / "a.xlsx").write_text("x")
    with pytest.raises(ValueError, match=r"unsupported file type '\.xlsx'"):
        read_measurement(tmp_path / "a.xlsx")
    with pytest.raises(ValueError, match="no such file"):
        read_measurement(tmp_path / "missing.csv")


def test_garbage_parquet_is_a_clear_error(tmp_path):
    path = tmp_path / "a.parquet"
    path.write_bytes(b"not parquet")
    with pytest.raises(ValueError, match=r"a\.parquet: cannot be read as Parquet"):
        read_measurement(path)
