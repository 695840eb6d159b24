import numpy as np
import pytest

from nrmm.lab import VirtualCell
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.module import ModuleConfig, VirtualModule, measure_module, representative_classes


def test_classes_cover_every_group_and_are_seeded():
    config = ModuleConfig(seed=4)
    classes = representative_classes(config)
    assert sum(c.n_groups for c in classes) == 192
    factors = [c.cell.capacity_factor for c in classes]
    assert factors == sorted(factors) and factors[0] < 1.0 < factors[-1]
    assert classes == representative_classes(ModuleConfig(seed=4))
    assert classes != representative_classes(ModuleConfig(seed=5))


@pytest.mark.slow
def test_uniform_module_equals_n_series_cells_at_the_parallel_share():
    config = ModuleConfig(
        n_series=10,
        n_parallel=2,
        capacity_sd=0.0,
        resistance_sd=0.0,
        n_classes=1,
        connection_resistance_ohm=0.01,
    )
    current = np.repeat([0.0, -40.0, 20.0], 50)
    module = VirtualModule(config).apply_current(current, 0.01)
    cell = VirtualCell(LfpCellConfig(), initial_soc=0.5).apply_current(current / 2.0, 0.01)
    expected = 10.0 * cell.voltage_V.to_numpy() + 0.01 * current
    assert module.voltage_V.to_numpy() == pytest.approx(expected, abs=1e-6)


@pytest.mark.slow
def test_measured_module_table_has_its_soc_and_range():
    config = ModuleConfig(n_series=192, n_classes=2)
    table = measure_module(
        VirtualModule(config),
        np.full(200, -17.6),
        0.01,
        initial_soc=0.9,
        capacity_Ah=8.8,
        voltage_offset_V=0.5,
    )
    assert table.soc.iloc[0] == pytest.approx(0.9, abs=1e-3)
    assert 550.0 < table.voltage_V.mean() < 700.0
    assert table.attrs["class_groups"] == [96, 96]


def test_bad_module_configuration():
    with pytest.raises(ValueError, match="n_classes"):
        ModuleConfig(n_series=3, n_classes=4)
    with pytest.raises(ValueError, match="n_series, n_parallel"):
        ModuleConfig(n_parallel=0)
