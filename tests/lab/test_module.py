import numpy as np
import pytest

from nrmm.lab import VirtualCell
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.module import (
    ModuleConfig,
    VirtualModule,
    cached_measure_module,
    measure_module,
    module_cells,
    representative_classes,
)


def test_classes_cover_every_group_and_are_seeded():
    config = ModuleConfig(seed=4)
    classes = representative_classes(config)
    assert sum(c.n_groups for c in classes) == 192
    factors = [c.cell.capacity_factor for c in classes]
    assert factors == sorted(factors) and factors[0] < 1.0 < factors[-1]
    assert classes == representative_classes(ModuleConfig(seed=4))
    assert classes != representative_classes(ModuleConfig(seed=5))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_module_cells_honour_the_configured_spread(seed):
    """384 cells: the sample σ of a normal draw is within ±15 % of σ (about 4 standard errors)."""
    config = ModuleConfig(capacity_sd=0.02, resistance_sd=0.05, seed=seed)
    cells = module_cells(config)
    assert len(cells) == 384
    capacity = np.array([c.capacity_factor for c in cells])
    contact = np.array([c.contact_resistance_ohm for c in cells])
    dc = config.cell_dc_resistance_ohm - config.cell.contact_resistance_ohm + contact
    assert capacity.mean() == pytest.approx(1.0, abs=0.005)
    assert capacity.std(ddof=1) == pytest.approx(0.02, rel=0.15)
    assert dc.mean() == pytest.approx(config.cell_dc_resistance_ohm, rel=0.01)
    assert dc.std(ddof=1) / dc.mean() == pytest.approx(0.05, rel=0.15)
    assert cells == module_cells(ModuleConfig(capacity_sd=0.02, resistance_sd=0.05, seed=seed))
    assert cells != module_cells(ModuleConfig(seed=seed + 10))


def test_classes_conserve_the_module_capacity():
    """The group-weighted class capacities sum to the groups' (each group: its cells' mean)."""
    config = ModuleConfig(seed=3)
    groups = np.array([c.capacity_factor for c in module_cells(config)]).reshape(192, 2)
    classes = representative_classes(config)
    assert len(classes) == 8 and {c.n_groups for c in classes} == {24}
    total = sum(c.n_groups * c.cell.capacity_factor for c in classes)
    assert total == pytest.approx(groups.mean(axis=1).sum(), rel=1e-12)


def test_no_spread_gives_identical_classes():
    config = ModuleConfig(capacity_sd=0.0, resistance_sd=0.0, n_classes=3)
    cells = {c.cell for c in representative_classes(config)}
    assert cells == {config.cell}


@pytest.mark.slow
def test_cached_module_measurement_is_reused(tmp_path):
    config = ModuleConfig(n_series=4, n_classes=1, capacity_sd=0.0, resistance_sd=0.0)
    current = np.repeat([0.0, -30.0, 15.0], 40)
    first = cached_measure_module(config, current, 0.01, 0.95, 8.8, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.parquet"))) == 1
    again = cached_measure_module(config, current, 0.01, 0.95, 8.8, cache_dir=tmp_path)
    np.testing.assert_array_equal(first.voltage_V.to_numpy(), again.voltage_V.to_numpy())
    assert again.attrs["class_groups"] == [4]
    other = cached_measure_module(config, current, 0.01, 0.95, 8.8, seed=1, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.parquet"))) == 2
    assert not np.array_equal(first.voltage_V.to_numpy(), other.voltage_V.to_numpy())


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
