import numpy as np
import pytest
from scipy.io import savemat

from nrmm.signals import c20_capacity_Ah, read_measurement, read_panasonic_mat, split_at_gaps
from nrmm.signals.timing import estimate_response_lag
from tests.conftest import PANASONIC_EXCERPTS, shared_file


@pytest.mark.slow
def test_drive_cycle_excerpt_reads_into_the_schema():
    table = read_measurement(PANASONIC_EXCERPTS / "25degC_NN_head.mat")
    assert list(table.columns) == [
        "time_s",
        "current_A",
        "voltage_V",
        "temperature_degC",
        "ambient_degC",
        "soc",
    ]
    assert table.attrs["capacity_Ah"] == 2.9
    assert table.soc.iloc[0] == pytest.approx(1.0)
    assert np.median(np.diff(table.time_s)) == pytest.approx(0.1, abs=0.002)


@pytest.mark.slow
def test_discharge_lowers_soc_by_the_coulomb_count():
    table = read_panasonic_mat(PANASONIC_EXCERPTS / "25degC_NN_head.mat", capacity_Ah=2.8)
    t, i = table.time_s.to_numpy(), table.current_A.to_numpy()
    assert i.min() < 0 and table.soc.iloc[-1] < table.soc.iloc[0]
    counted = np.sum(i[1:] * np.diff(t)) / 3600.0 / 2.8
    assert table.soc.iloc[-1] - table.soc.iloc[0] == pytest.approx(counted, abs=2e-3)


def test_hidden_pause_becomes_a_gap_and_splits_the_record():
    table = read_panasonic_mat(PANASONIC_EXCERPTS / "25degC_Cycle_1_pause.mat")
    ((_, duration),) = table.attrs["pauses"]
    assert duration / 3600.0 == pytest.approx(16.42, abs=0.01)
    parts = split_at_gaps(table, max_gap_s=60.0)
    assert len(parts) == 2
    assert parts[1].time_s.iloc[0] - parts[0].time_s.iloc[-1] > duration


@pytest.mark.slow
def test_voltage_follows_current_by_one_sample():
    table = read_panasonic_mat(PANASONIC_EXCERPTS / "25degC_NN_head.mat")
    assert estimate_response_lag(table) == 1


def test_missing_chamber_temperature_is_left_out_and_noted():
    table = read_panasonic_mat(PANASONIC_EXCERPTS / "0degC_HWFET_head.mat")
    assert "ambient_degC" not in table.columns
    assert "ambient_degC left out" in table.attrs["notes"][0]


def test_c20_capacity_with_offset_correction():
    # Expectation from the data notes: about 10 mA offset; corrected capacity about 2.79 Ah.
    result = c20_capacity_Ah(read_panasonic_mat(PANASONIC_EXCERPTS / "25degC_C20_OCV.mat"))
    assert result["discharge_Ah"] == pytest.approx(2.995, abs=0.01)
    assert result["charge_Ah"] == pytest.approx(2.614, abs=0.01)
    assert abs(result["offset_A"]) == pytest.approx(0.010, abs=0.002)
    assert result["capacity_Ah"] == pytest.approx(2.79, abs=0.02)


def test_wrong_struct_and_missing_field_are_named(tmp_path):
    savemat(tmp_path / "other.mat", {"data": np.zeros(3)})
    with pytest.raises(ValueError, match=r"other.mat: expected a struct 'meas'.*\['data'\]"):
        read_panasonic_mat(tmp_path / "other.mat")
    savemat(tmp_path / "partial.mat", {"meas": {"Time": np.arange(3.0), "Voltage": np.ones(3)}})
    with pytest.raises(ValueError, match=r"partial.mat: struct 'meas' lacks field\(s\)"):
        read_panasonic_mat(tmp_path / "partial.mat")


def test_bad_capacity_is_refused():
    with pytest.raises(ValueError, match="capacity_Ah: expected a positive"):
        read_panasonic_mat(PANASONIC_EXCERPTS / "25degC_NN_head.mat", capacity_Ah=0.0)


@pytest.mark.parametrize(
    ("relative", "hours"),
    [
        ("25degC/Drive cycles/03-18-17_02.17 25degC_Cycle_1_Pan18650PF.mat", [16.42, 3.05]),
        ("10degC/Drive Cycles/03-28-17_18.18 10degC_Cycle_2_Pan18650PF.mat", [185.64]),
        ("0degC/Drive cycles/05-30-17_20.16 0degC_Cycle_2_Pan18650PF.mat", [35.95]),
        ("25degC/Drive cycles/03-19-17_03.25 25degC_Cycle_2_Pan18650PF.mat", []),
    ],
)
@pytest.mark.slow
def test_known_hidden_pauses_in_the_full_data(relative, hours):
    table = read_panasonic_mat(shared_file(relative))
    found = [d / 3600.0 for _, d in table.attrs["pauses"]]
    assert found == pytest.approx(hours, abs=0.02)
