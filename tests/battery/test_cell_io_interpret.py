"""Cell model end to end: JSON round trip, bad files, interpretation against known R and OCV."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.interpret import lookup_tables, steady_state
from nrmm.battery.models.io import load_model, model_to_dict, save_model
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import GAMMA4, GAMMA5, PartitionTerm, get_structure

from .conftest import ocv, synthetic_cell

STRUCTURE = GAMMA4.with_changes(
    name="test",
    inputs=(InputTerm("soc_counted", 1), InputTerm("current_A", 2)),
    partitions=(
        PartitionTerm("soc_counted", 0.6),
        PartitionTerm("hyst", 0.05, cuts=(0.0,), splittable=False),
    ),
    output_order=1,
    n_local_models=6,
)


@pytest.fixture(scope="module")
def fitted(cell_table):
    return LmnCellModel(STRUCTURE).fit(cell_table)


@pytest.mark.slow
def test_cell_model_tracks_the_synthetic_cell(fitted):
    check = synthetic_cell(seed=1, duration_s=3000.0)
    err = fitted.simulate(check) - check["voltage_V"].to_numpy()
    assert np.sqrt(np.mean(err**2)) < 5e-3


def test_internal_resistance_and_ocv_are_recovered(fitted):
    soc = np.array([0.4, 0.6, 0.7])
    charge = steady_state(fitted, soc, 25.0, 1.0)
    discharge = steady_state(fitted, soc, 25.0, -1.0)
    # steady state: R + R_rc = 35 mΩ; OCV at zero current
    np.testing.assert_allclose(charge["r_int_ohm"], 0.035, atol=0.004)
    np.testing.assert_allclose(discharge["r_int_ohm"], 0.035, atol=0.004)
    np.testing.assert_allclose(discharge["voltage_V"], ocv(soc), atol=0.01)
    np.testing.assert_allclose(charge["voltage_V"], ocv(soc), atol=0.01)
    tables = lookup_tables(fitted, soc_grid=soc, temperature_grid_degC=[25.0])
    assert np.shape(tables["r_int_discharge_ohm"]) == (3, 1)


@pytest.mark.slow
def test_charge_and_discharge_resistance_are_told_apart():
    table = synthetic_cell(r_charge=0.015, r_discharge=0.035)
    model = LmnCellModel(STRUCTURE).fit(table)
    soc = np.array([0.5, 0.6])
    r_ch = steady_state(model, soc, 25.0, 1.0)["r_int_ohm"]
    r_dis = steady_state(model, soc, 25.0, -1.0)["r_int_ohm"]
    assert np.all(r_dis - r_ch > 0.01)


@pytest.mark.slow
def test_json_round_trip_gives_identical_outputs(fitted, tmp_path, cell_table):
    path = save_model(fitted, tmp_path / "cell.json")
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.simulate(cell_table), fitted.simulate(cell_table))
    np.testing.assert_array_equal(loaded.predict(cell_table, 3), fitted.predict(cell_table, 3))
    assert "pickle" not in path.read_text()


@pytest.mark.slow
def test_ecm_round_trip_and_fit(cell_table, tmp_path):
    ecm = Ecm2RcModel(soc_nodes=5).fit(cell_table)
    assert ecm.fit_info_["rmse_V"] < 0.01
    loaded = load_model(save_model(ecm, tmp_path / "ecm.json"))
    np.testing.assert_array_equal(loaded.simulate(cell_table), ecm.simulate(cell_table))
    dc = ecm.r0_ohm_ + ecm.r1_ohm_ + ecm.r2_ohm_  # steady-state resistance R + R_rc
    np.testing.assert_allclose(dc[1:-1].mean(), 0.035, atol=0.005)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(format="other"), "expected format"),
        (lambda d: d.update(version=99), "unsupported model file version"),
        (lambda d: d.update(kind="nn"), "expected kind"),
        (lambda d: d["model"]["network"].update(theta=[[1.0, 2.0]]), "theta"),
        (lambda d: d["model"]["network"]["scalers"].pop("current_A"), "scalers"),
        (lambda d: d["model"].pop("dt_s"), "dt_s"),
        (lambda d: d["model"]["network"].update(partition_columns=["x", "y"]), "partition"),
    ],
)
def test_bad_model_files_are_rejected(fitted, tmp_path, mutate, message):
    data = model_to_dict(fitted)
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        load_model(path)


def test_not_json_is_rejected(tmp_path):
    path = tmp_path / "bad.json"
    path.write_bytes(b"\x80\x04pickle")
    with pytest.raises(ValueError, match="not a JSON model file"):
        load_model(path)


def test_mismatched_inputs_are_rejected(fitted, cell_table):
    with pytest.raises(ValueError, match=r"dt_s = 0\.1"):
        fitted.simulate(cell_table.assign(time_s=cell_table["time_s"] * 2))
    with pytest.raises(ValueError, match="start SoC is unknown"):
        fitted.simulate(cell_table.drop(columns="soc"))


def test_presets_match_tables_3_1_and_3_2():
    g5 = get_structure("Γ5")
    # Table 3.2 with a full-rank regressor: SoC as one term, the relaxation input with its
    # filter's order (three lags) instead of SoC order 1 and relaxation order 3
    assert [(t.column, t.order) for t in g5.inputs] == [
        ("soc_counted", 0),
        ("current_A", 5),
        ("relax_A", 2),
    ]
    assert g5.output_order == 5 and g5.n_local_models == 30
    assert {p.column: p.k_sigma for p in g5.partitions} == {
        "soc_counted": 0.6,
        "hyst": 0.05,
        "temperature_degC": 0.6,
    }
    assert g5.n_initial_partitions == 6
    assert [p.column for p in g5.partitions if p.splittable] == ["soc_counted"]
    g3 = get_structure("gamma3")
    assert {p.column: p.k_sigma for p in g3.partitions}["current_A"] == 0.05
    assert get_structure("gamma1").partitions[0].k_sigma == 0.75
    assert GAMMA5.uses_relaxation and not GAMMA4.uses_relaxation
    with pytest.raises(ValueError, match="expected one of"):
        get_structure("gamma9")


def test_prepare_records_splits_at_gaps_and_carries_hysteresis(cell_table):
    gap = cell_table.copy()
    gap.loc[30000:, "time_s"] += 3600.0
    gap.loc[29950:29999, "current_A"] = 0.0
    records = prepare_records(gap, 0.1, max_gap_s=60.0)
    assert len(records) == 2
    assert records[1]["time_s"].iloc[0] >= 3600.0
    last = np.sign(
        gap["current_A"].to_numpy()[:29950][gap["current_A"].to_numpy()[:29950] != 0][-1]
    )
    assert records[1].attrs["hysteresis_start"] == last
