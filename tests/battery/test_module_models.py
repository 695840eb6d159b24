"""Module models Σ1..Σ4 (eq. 2.25-2.30): known module resistance and offset are recovered."""

from __future__ import annotations

import numpy as np
import pandas as pd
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


class OhmicCell:
    """An exact reference cell: ``V = 3.2 V + 0.5 V · SoC + R I`` with the SoC counted from
    ``soc0`` over the table's current (what ``ModuleModel`` needs of a cell model)."""

    warmup_samples = 2

    def __init__(self, resistance_ohm, capacity_Ah=4.0, soc0=0.7):
        self.resistance_ohm, self.capacity_Ah, self.soc0 = resistance_ohm, capacity_Ah, soc0

    def simulate(self, table, y_init=None):
        current = table["current_A"].to_numpy(float)
        soc = self.soc0 + np.cumsum(current) * 0.1 / 3600.0 / self.capacity_Ah
        return 3.2 + 0.5 * soc + self.resistance_ohm * current


def _class_module(kind_terms, n_groups, class_resistance, class_capacity, n_parallel=2):
    """Module voltage of cell classes (``n_groups`` series groups each, capacity factor and
    resistance per class) plus the module terms; current positive charges."""
    rng = np.random.default_rng(7)
    current = np.repeat(rng.uniform(-80.0, 60.0, 300), 10)
    table = pd.DataFrame({"time_s": 0.1 * np.arange(current.size), "current_A": current})
    cell_current = table.assign(current_A=current / n_parallel)
    voltage = sum(
        n * OhmicCell(r, capacity_Ah=4.0 * c).simulate(cell_current)
        for n, r, c in zip(n_groups, class_resistance, class_capacity, strict=True)
    )
    table["voltage_V"] = voltage + kind_terms(current)
    return table


def test_fit_recovers_module_terms_for_a_spread_of_cell_classes():
    """Classes spread in resistance (around the model cell's 8 mΩ) and in capacity: the fit
    finds the connection resistance plus the classes' mean resistance excess, n Σ(r_k − r)/p
    weighted by the groups, and the offset. The capacity factors have a group-weighted harmonic
    mean of 1, so on a linear OCV their SoC terms sum to the nominal cell's."""
    n_groups = np.array([30, 50, 60, 52])
    class_resistance = np.array([0.0074, 0.0079, 0.0082, 0.0086])
    raw = np.array([0.97, 0.99, 1.01, 1.03])
    class_capacity = raw * np.sum(n_groups / raw) / n_groups.sum()
    assert np.sum(n_groups / class_capacity) == pytest.approx(n_groups.sum())
    n_series, r_model = int(n_groups.sum()), 0.008
    excess = float(np.sum(n_groups * (class_resistance - r_model)) / 2)
    table = _class_module(lambda i: 0.04 * i + 0.5, n_groups, class_resistance, class_capacity)
    model = ModuleModel(OhmicCell(r_model), n_series, 2, "sigma3").fit(table)
    assert model.parameters()["resistance_ohm"] == pytest.approx(0.04 + excess, abs=1e-9)
    assert model.parameters()["offset_V"] == pytest.approx(0.5, abs=1e-7)
    sigma1 = ModuleModel(OhmicCell(r_model), n_series, 2, "sigma1").fit(table)
    assert np.abs(sigma1.simulate(table) - table["voltage_V"]).max() > 1.0
    np.testing.assert_allclose(model.simulate(table), table["voltage_V"], atol=1e-6)


def test_sigma4_recovers_per_sign_terms_for_a_spread_of_cell_classes():
    n_groups, class_resistance = np.array([100, 92]), np.array([0.0075, 0.0087])
    n_series, r_model = 192, 0.008
    excess = float(np.sum(n_groups * (class_resistance - r_model)) / 2)
    terms = lambda i: np.where(i > 0, 0.05 * i + 0.2, 0.03 * i - 0.1)  # noqa: E731
    table = _class_module(terms, n_groups, class_resistance, np.ones(2))
    p = ModuleModel(OhmicCell(r_model), n_series, 2, "sigma4").fit(table).parameters()
    assert p["resistance_charge_ohm"] == pytest.approx(0.05 + excess, abs=1e-9)
    assert p["resistance_discharge_ohm"] == pytest.approx(0.03 + excess, abs=1e-9)
    assert p["offset_charge_V"] == pytest.approx(0.2, abs=1e-7)
    assert p["offset_discharge_V"] == pytest.approx(-0.1, abs=1e-7)
