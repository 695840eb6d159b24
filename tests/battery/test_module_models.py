"""Module models Σ1..Σ4 (eq. 2.25-2.30): known module resistance and offset are recovered."""

from __future__ import annotations

import numpy as np
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.module import ModuleModel

from .conftest import synthetic_cell
from .test_observers import STRUCTURE

N_SERIES, N_PARALLEL = 12, 2


@pytest.fixture(scope="module")
def cell_model(cell_table):
    return LmnCellModel(STRUCTURE).fit(cell_table)


def _module_table(cell_model, r_charge, r_discharge, v_charge, v_discharge, seed=1):
    """A module of exact cells: n V_cell(I/p) + R± I + V_off± (current positive charges)."""
    cell = synthetic_cell(seed=seed, duration_s=2000.0)
    module = cell.copy()
    module.attrs = dict(cell.attrs)
    current = N_PARALLEL * cell["current_A"].to_numpy()
    charge = current > 0.0
    terms = np.where(charge, r_charge, r_discharge) * current + np.where(
        charge, v_charge, v_discharge
    )
    module["current_A"] = current
    module["voltage_V"] = N_SERIES * cell_model.simulate(cell) + terms
    return module


@pytest.mark.slow
def test_sigma1_is_n_series_cell_voltages(cell_model):
    table = _module_table(cell_model, 0.0, 0.0, 0.0, 0.0)
    model = ModuleModel(cell_model, N_SERIES, N_PARALLEL, "sigma1").fit(table)
    np.testing.assert_allclose(model.simulate(table), table["voltage_V"], atol=1e-9)
    assert model.parameters()["resistance_ohm"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sigma2", "sigma3"])
def test_sigma2_and_sigma3_recover_resistance_and_offset(cell_model, kind):
    offset = 0.0 if kind == "sigma2" else 0.35
    table = _module_table(cell_model, 0.04, 0.04, offset, offset)
    model = ModuleModel(cell_model, N_SERIES, N_PARALLEL, kind).fit(table)
    p = model.parameters()
    assert p["resistance_ohm"] == pytest.approx(0.04, abs=1e-5)
    assert p["offset_V"] == pytest.approx(offset, abs=1e-5)
    np.testing.assert_allclose(model.simulate(table), table["voltage_V"], atol=1e-6)


@pytest.mark.slow
def test_sigma4_recovers_resistance_and_offset_per_current_sign(cell_model):
    table = _module_table(cell_model, 0.05, 0.03, 0.2, -0.1)
    model = ModuleModel(cell_model, N_SERIES, N_PARALLEL, "sigma4").fit([table])
    p = model.parameters()
    assert p["resistance_charge_ohm"] == pytest.approx(0.05, abs=1e-5)
    assert p["resistance_discharge_ohm"] == pytest.approx(0.03, abs=1e-5)
    assert p["offset_charge_V"] == pytest.approx(0.2, abs=1e-5)
    assert p["offset_discharge_V"] == pytest.approx(-0.1, abs=1e-5)
    sigma3 = ModuleModel(cell_model, N_SERIES, N_PARALLEL, "sigma3").fit(table)
    err3 = np.mean((sigma3.simulate(table) - table["voltage_V"]) ** 2)
    err4 = np.mean((model.simulate(table) - table["voltage_V"]) ** 2)
    assert err4 < 1e-3 * err3


def test_cell_table_scales_current_and_voltage(cell_model):
    table = _module_table(cell_model, 0.0, 0.0, 0.0, 0.0)
    cell = ModuleModel(cell_model, N_SERIES, N_PARALLEL).cell_table(table)
    np.testing.assert_allclose(cell["current_A"] * N_PARALLEL, table["current_A"])
    np.testing.assert_allclose(cell["voltage_V"] * N_SERIES, table["voltage_V"])
    assert cell.attrs["capacity_Ah"] == table.attrs["capacity_Ah"] / N_PARALLEL


def test_bad_configuration_is_rejected(cell_model):
    table = _module_table(cell_model, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="sigma1"):
        ModuleModel(cell_model, N_SERIES, N_PARALLEL, "sigma9").fit(table)
    with pytest.raises(ValueError, match="n_parallel"):
        ModuleModel(cell_model, N_SERIES, 0).fit(table)
    with pytest.raises(ValueError, match="not fitted"):
        ModuleModel(cell_model, N_SERIES, N_PARALLEL).simulate(table)
