"""The onboard BMS on the LMN plant pack: its estimators on the plant's own cell model."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from nrmm.battery.estimation.coulomb import CoulombCounter
from nrmm.battery.estimation.fuzzy import FuzzySocObserver
from nrmm.battery.models.io import save_model
from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.bms_parameters import BmsParameters, PackSensorErrors
from nrmm.powertrain.lmn_pack import DEFAULT_CELL_MODEL, LmnPack, load_cell_model
from nrmm.simulation import simulate
from nrmm.simulation.bms import (
    BmsModelMismatchWarning,
    ecm_from_cell_tables,
    make_bms,
    make_estimator,
)
from nrmm.simulation.lmn_ekf import LmnEkfSocEstimator
from tests.conftest import identical_cells_config

DT = 0.01


@pytest.fixture(scope="module")
def model():
    return load_cell_model(DEFAULT_CELL_MODEL)


@pytest.fixture(scope="module")
def config():
    return identical_cells_config()  # the LMN pack of one cell model, as the estimators have


def _drive(pack: LmnPack, n_steps: int, seed: int = 3):
    """Pack current, voltage, temperature and true SoC under a seeded random current (the
    temperature the step's voltage was computed at: the start-of-step one)."""
    state = pack.initial_state()
    rng = np.random.default_rng(seed)
    rows, current = [], 0.0
    for _ in range(n_steps):
        voltage = pack.voltage_V(state, current)
        temperature = state.temperature_degC
        state = pack.step(state, current, DT)
        rows.append((current, voltage, temperature, state.soc))
        current = float(rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 60.0))
    return np.array(rows)


def _estimate(estimator, rows, soc0, n_s=1, n_p=1):
    estimator.reset(soc0)
    return np.array(
        [
            estimator.step(i / n_p, v / n_s, t, 0.0 if k == 0 else DT).soc
            for k, (i, v, t, _) in enumerate(rows)
        ]
    )


@pytest.mark.slow
def test_lmn_ekf_on_exact_signals_reproduces_the_plant_cells_soc(model, config):
    """Same network, same current: zero innovation, the estimate is the coulomb-counted SoC
    of the plant's cells (at pack level, the n_s × n_p scaling is exact too)."""
    battery = replace(config.battery, initial_soc=0.3)
    rows = _drive(LmnPack(battery, model), 400)
    n_s, n_p = battery.n_series, battery.n_parallel
    cell_level = _estimate(LmnEkfSocEstimator(model), rows, 0.3, n_s, n_p)
    pack_filter = LmnEkfSocEstimator(
        model, measurement_noise_V=0.005 * n_s, n_series=n_s, n_parallel=n_p
    )  # the same filter as the cell-level one (default 5 mV per cell)
    pack_level = _estimate(pack_filter, rows, 0.3)
    np.testing.assert_allclose(cell_level, rows[:, 3], atol=1e-9)
    np.testing.assert_allclose(pack_level, cell_level, atol=1e-9)


def test_lmn_ekf_converges_from_a_wrong_start_where_the_ocv_is_steep(model, config):
    battery = replace(config.battery, initial_soc=0.3)
    rows = _drive(LmnPack(battery, model), 400)
    est = _estimate(LmnEkfSocEstimator(model, initial_soc_sd=0.05), rows, 0.33, 192, 2)
    error = np.abs(est - rows[:, 3])
    assert error[-100:].max() < 0.003  # from the 3 %-points it started off


def test_the_lmn_plants_default_estimators_use_its_cell_model_and_capacity(model, config):
    battery, cell = config.battery, ParallelHybridPlant(config).pack_model.cell
    assert model.capacity_Ah_ != pytest.approx(battery.cell_capacity_Ah, rel=0.005)
    ekf = make_estimator(replace(BmsParameters(), soc_source="ekf"), battery, cell, DT)
    assert isinstance(ekf, LmnEkfSocEstimator)
    assert ekf.capacity_Ah == pytest.approx(model.capacity_Ah_)
    counter = make_estimator(replace(BmsParameters(), soc_source="coulomb"), battery, cell, DT)
    assert isinstance(counter, CoulombCounter)
    counter.reset(0.5)  # 1 h at the cell capacity empties the cell
    soc = counter.step(-model.capacity_Ah_ * battery.n_parallel, 3.3, 25.0, 0.0)
    soc = counter.step(-model.capacity_Ah_ * battery.n_parallel, 3.3, 25.0, 1800.0)
    assert soc.soc == pytest.approx(0.0, abs=1e-9)
    fuzzy = make_estimator(replace(BmsParameters(), soc_source="fuzzy"), battery, cell, DT)
    assert isinstance(fuzzy, FuzzySocObserver)
    assert fuzzy.model.capacity_Ah_ == model.capacity_Ah_
    assert fuzzy.model.network_.theta.tobytes() == model.network_.theta.tobytes()


def test_a_model_file_of_another_capacity_is_warned_about_by_its_fields(model, config, tmp_path):
    battery, cell = config.battery, ParallelHybridPlant(config).pack_model.cell
    other = save_model(ecm_from_cell_tables(cell, 4.4, 0.99, DT), tmp_path / "other.json")
    same = save_model(
        ecm_from_cell_tables(cell, model.capacity_Ah_, 0.99, DT), tmp_path / "same.json"
    )
    bms = BmsParameters(soc_source="ekf", model_file=str(other))
    with pytest.warns(BmsModelMismatchWarning, match=r"capacity_Ah of bms.model_file.*4.4 Ah"):
        make_estimator(bms, battery, cell, DT)
    with pytest.warns(BmsModelMismatchWarning, match=r"battery.cell_model_file"):
        make_estimator(bms, battery, cell, DT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BmsModelMismatchWarning)
        make_estimator(replace(bms, model_file=str(same)), battery, cell, DT)  # no warning
        ecm_battery = battery.with_pack_model("ecm")  # its cells have the 4.4 Ah
        make_estimator(bms, ecm_battery, cell, DT)


def _run(config, source: str | None, seconds: float):
    cycle = reference_cycle(3).iloc[: int(seconds / DT)]
    plant = ParallelHybridPlant(config)
    bms = None
    if source is not None:
        params = BmsParameters(sensors=PackSensorErrors.ideal(), current_zero_calibration_s=0.0)
        bms = make_bms(params, config.battery, plant.pack_model.cell, config.dt_s, source)
    return simulate(cycle, make_strategy("hybrid-rule"), plant, bms=bms)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["ekf", "fuzzy"])
def test_estimated_soc_run_on_the_lmn_pack_equals_the_true_soc_run(config, source):
    """Ideal sensors, started at the truth. Stated tolerance: the estimate within 1e-5 of
    the plant's SoC, fuel and NOx within 0.01 % of the true-SoC run."""
    true = _run(config, None, 30.0)
    est = _run(config, source, 30.0)
    assert est.summary["soc_estimation_max_error"] < 1e-5
    for key in ("fuel_g", "nox_g"):
        assert est.summary[key] == pytest.approx(true.summary[key], rel=1e-4)
    np.testing.assert_allclose(est.table["soc"], true.table["soc"], atol=1e-5)
