import numpy as np
import pandas as pd
import pytest

from nrmm.signals import validate_measurement


def test_valid_table_passes_unchanged(simple_table):
    assert validate_measurement(simple_table, "x.csv") is simple_table


def test_not_a_dataframe_is_a_type_error():
    with pytest.raises(TypeError, match="expected a pandas DataFrame"):
        validate_measurement({"time_s": [0, 1]})


def test_missing_column_is_named(simple_table):
    with pytest.raises(ValueError, match=r"x.csv: missing column\(s\) \['voltage_V'\]"):
        validate_measurement(simple_table.drop(columns="voltage_V"), "x.csv")


def test_nan_names_column_and_first_row(simple_table):
    simple_table.loc[7, "temperature_degC"] = np.nan
    simple_table.loc[9, "temperature_degC"] = np.inf
    with pytest.raises(ValueError, match=r"x.csv: column 'temperature_degC' row 7: .*2 non-finite"):
        validate_measurement(simple_table, "x.csv")


def test_time_must_increase_strictly(simple_table):
    simple_table.loc[5, "time_s"] = simple_table.loc[4, "time_s"]
    with pytest.raises(ValueError, match=r"column 'time_s' row 5: expected strictly increasing"):
        validate_measurement(simple_table, "x.csv")


@pytest.mark.parametrize(
    ("column", "factor", "hint"),
    [
        ("voltage_V", 1000.0, "mV"),
        ("current_A", 1000.0 * 5, "mA"),
        ("temperature_degC", None, "kelvin"),
    ],
)
def test_unit_slips_are_caught_and_named(simple_table, column, factor, hint):
    if factor is None:
        simple_table[column] = simple_table[column] + 273.15
    else:
        simple_table[column] = simple_table[column] * factor
    with pytest.raises(ValueError, match=rf"column '{column}' row 0: .*{hint}"):
        validate_measurement(simple_table, "x.csv")


def test_soc_in_percent_is_caught(simple_table):
    simple_table["soc"] = np.linspace(90.0, 80.0, len(simple_table))
    with pytest.raises(ValueError, match=r"column 'soc' row 0: value 90 .*%"):
        validate_measurement(simple_table)


def test_non_numeric_column_is_named(simple_table):
    simple_table["voltage_V"] = ["a"] * len(simple_table)
    with pytest.raises(ValueError, match="column 'voltage_V' is not numeric"):
        validate_measurement(simple_table, "x.csv")


def test_single_sample_is_refused(simple_table):
    with pytest.raises(ValueError, match="at least 2 samples"):
        validate_measurement(pd.DataFrame(simple_table.iloc[:1]))
