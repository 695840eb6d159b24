"""The pack's sensor model and the onboard BMS in the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.bms_parameters import (
    IDEAL_CHANNEL,
    BmsParameters,
    PackSensorErrors,
    SensorChannelErrors,
    bms_from_mapping,
)
from nrmm.powertrain.maps import Curve, GridMap
from nrmm.powertrain.pack import LFP_CELL_TABLES, EquivalentCircuitPack, PackState
from nrmm.simulation import simulate
from nrmm.simulation.bms import ecm_from_cell_tables, make_bms
from nrmm.simulation.sensors import PackSensors, SensorChannel
from nrmm.simulation.soc_source_comparison import compare_soc_sources
from tests.conftest import ecm_plant, identical_cells_config

N_SAMPLES = 200_000


def _readings(errors: SensorChannelErrors, true_value: float, seed: int = 3) -> np.ndarray:
    channel = SensorChannel(errors, 0.01, np.random.default_rng(seed))
    return np.array([channel.read(true_value) for _ in range(N_SAMPLES)])


def test_offset_gain_and_noise_match_their_settings():
    errors = SensorChannelErrors(
        full_scale=200.0, offset_percent_full_scale=0.5, gain_error_percent=2.0, noise_sd=1.0
    )
    y = _readings(errors, 50.0)
    # mean = (1 + g) y + offset = 1.02 * 50 + 1; its standard error is 1/sqrt(2e5) = 0.0022
    assert y.mean() == pytest.approx(52.0, abs=0.01)
    assert y.std() == pytest.approx(1.0, rel=0.01)


def test_dropout_rate_matches_its_setting():
    y = _readings(SensorChannelErrors(dropout_probability=0.05), 3.3)
    rate = np.mean(np.isnan(y))
    # binomial standard error sqrt(0.05 * 0.95 / 2e5) = 0.0005
    assert rate == pytest.approx(0.05, abs=0.002)
    assert np.all(y[np.isfinite(y)] == 3.3)


def test_a_stuck_sensor_repeats_one_reading_for_its_duration():
    errors = SensorChannelErrors(noise_sd=1.0, stuck_probability=0.001, stuck_duration_s=0.5)
    y = _readings(errors, 0.0)
    same = np.flatnonzero(np.diff(y) == 0.0)  # noise never repeats a value by chance
    assert same.size > 0
    runs = np.split(same, np.flatnonzero(np.diff(same) > 1) + 1)
    lengths = {len(r) for r in runs}
    assert lengths <= {49}  # 50 equal samples (0.5 s at 10 ms): 49 equal neighbours
    # episodes start at rate p per free sample: about 2e5 / (1/0.001 + 50) = 190
    assert 140 < len(runs) < 240


def test_ideal_sensors_read_the_truth_and_the_seed_fixes_the_noise():
    ideal = PackSensors(PackSensorErrors.ideal(), 0.01, seed=0)
    assert ideal.read(12.5, 630.0, 25.0) == (12.5, 630.0, 25.0)
    a, b = (PackSensors(PackSensorErrors(), 0.01, seed=7) for _ in range(2))
    readings_a = [a.read(10.0, 630.0, 25.0) for _ in range(100)]
    assert readings_a == [b.read(10.0, 630.0, 25.0) for _ in range(100)]


def test_bms_section_refuses_unknown_keys_and_bad_values_by_name():
    with pytest.raises(ValueError, match=r"\[bms.current_sensor\] noise_sd_V"):
        bms_from_mapping({"current_sensor": {"noise_sd_V": 1.0}})
    with pytest.raises(ValueError, match="dropout_probability"):
        bms_from_mapping({"voltage_sensor": {"dropout_probability": 1.5}})
    with pytest.raises(ValueError, match=r"bms\.soc_source"):
        bms_from_mapping({"soc_source": "oracle"})
    parsed = bms_from_mapping({"soc_source": "ekf", "current_sensor": {"noise_sd_A": 2.0}})
    assert parsed.sensors.current.noise_sd == 2.0
    assert parsed.sensors.current.offset == pytest.approx(1.0)  # default 0.5 % of 200 A


def test_ecm_from_cell_tables_reproduces_the_pack_cell_exactly():
    """The EKF's model (OCV + R_0 i on the refined grid) equals the plant's cell tables."""
    model = ecm_from_cell_tables(LFP_CELL_TABLES, 4.4, 0.99, 0.01)
    ocv = GridMap(model.soc_grid_, model.temperature_grid_, model.ocv_V_)
    r0 = GridMap(model.soc_grid_, model.temperature_grid_, model.r0_ohm_)
    assert np.all(model.r1_ohm_ == 0.0) and np.all(model.r2_ohm_ == 0.0)
    pack = EquivalentCircuitPack(cell=LFP_CELL_TABLES)
    n_s, n_p = pack.params.n_series, pack.params.n_parallel
    rng = np.random.default_rng(0)
    for soc, temp, current in zip(
        rng.uniform(0, 1, 200), rng.uniform(-5, 45, 200), rng.uniform(-200, 200, 200), strict=True
    ):
        expected = pack.voltage_V(PackState(soc, temp), current) / n_s
        got = ocv.scalar(soc, temp) + r0.scalar(soc, temp) * current / n_p
        assert got == pytest.approx(expected, abs=1e-12)
    assert Curve(model.soc_grid_, model.ocv_V_[:, 0]).scalar(0.5) == pytest.approx(3.295)


def test_fuzzy_without_any_lmn_cell_model_is_refused_clearly():
    plant = ecm_plant()  # the ECM pack: no LMN of the plant to fall back on
    with pytest.raises(ValueError, match=r"fuzzy.*an LMN cell model: bms.model_file"):
        make_bms(BmsParameters(), plant.config.battery, plant.pack.cell, 0.01, "fuzzy")


def test_comparison_of_identical_runs_is_zero_and_corrects_with_the_true_soc():
    base = {
        "fuel_g": 100.0, "co_g": 1.0, "hc_g": 1.0, "nox_g": 10.0, "soot_g": 0.1,
        "delta_soc": 0.0, "time_soc_outside_s": 0.0, "time_current_outside_s": 0.0,
        "time_voltage_outside_s": 0.0, "time_speed_below_min_s": 0.0,
        "time_speed_above_max_s": 0.0,
    }  # fmt: skip
    same = compare_soc_sources(base, base)
    assert same["fuel_change"] == 0.0 and same["fuel_corrected_change"] == 0.0
    charged = {**base, "fuel_g": 101.175, "delta_soc": 0.001, "time_soc_outside_s": 2.0}
    c = compare_soc_sources(charged, base, soc_value_g=1175.0)
    # 1.175 g more fuel stored as 0.001 SoC: the corrected fuel is unchanged
    assert c["fuel_corrected_change"] == pytest.approx(0.0, abs=1e-12)
    assert c["estimate_added_time_soc_outside_s"] == 2.0


def _run(
    strategy_name: str,
    sensors: PackSensorErrors | None,
    source: str,
    seconds: float,
    calibration_s: float = 0.0,
):
    cycle = reference_cycle(1).iloc[: int(seconds / 0.01)]
    plant = ParallelHybridPlant(identical_cells_config())  # the estimator's cell is the plant's
    bms = None
    if sensors is not None:
        params = BmsParameters(sensors=sensors, current_zero_calibration_s=calibration_s)
        bms = make_bms(params, plant.config.battery, plant.pack.cell, plant.dt_s, source)
    return simulate(cycle, make_strategy(strategy_name), plant, bms=bms)


@pytest.mark.slow
def test_coulomb_on_ideal_sensors_started_at_the_truth_equals_the_true_soc_run():
    true = _run("hybrid-rule", None, "true", 20.0)
    est = _run("hybrid-rule", PackSensorErrors.ideal(), "coulomb", 20.0)
    # the same arithmetic per cell as the plant per pack: equal to rounding
    assert est.summary["soc_estimation_max_error"] < 1e-12
    assert est.summary["fuel_g"] == pytest.approx(true.summary["fuel_g"], rel=1e-9)
    np.testing.assert_allclose(est.table["soc"], true.table["soc"], atol=1e-12)


@pytest.mark.slow
def test_ekf_on_ideal_sensors_started_at_the_truth_matches_the_true_soc_run():
    """Stated tolerance: estimate within 1e-4 of the SoC, fuel and NOx within 0.05 %."""
    true = _run("hybrid-rule", None, "true", 20.0)
    est = _run("hybrid-rule", PackSensorErrors.ideal(), "ekf", 20.0)
    assert est.summary["soc_estimation_max_error"] < 1e-4
    for key in ("fuel_g", "nox_g"):
        assert est.summary[key] == pytest.approx(true.summary[key], rel=5e-4)
    np.testing.assert_allclose(est.table["soc"], true.table["soc"], atol=1e-4)


@pytest.mark.slow
def test_the_ems_sees_the_estimate_and_the_table_keeps_the_truth():
    est = _run("hybrid-rule", PackSensorErrors(), "coulomb", 20.0)
    table = est.table
    # coulomb counting with a +1 A offset drifts upwards from the truth: never corrected
    drift = table["soc_estimated"].to_numpy() - table["soc"].to_numpy()
    expected_drift = 1.0 * 20.0 / (3600.0 * 8.8)  # 1 A offset for 20 s into 8.8 Ah
    assert drift[-1] == pytest.approx(expected_drift, rel=0.15)
    noise = table["current_measured_A"] - table["current_A"].shift(1).fillna(0.0)
    assert noise.std() == pytest.approx(1.0, rel=0.1)
    assert math.isfinite(est.summary["soc_estimation_rmse"])


@pytest.mark.slow
def test_the_key_on_zero_calibration_removes_the_current_offset():
    """2 s of readings at zero current: the 1 A offset is known to 1 A / sqrt(200) = 0.07 A."""
    est = _run("hybrid-rule", PackSensorErrors(), "coulomb", 20.0, calibration_s=2.0)
    assert est.summary["current_zero_calibration_A"] == pytest.approx(1.0, abs=0.25)
    drift = est.table["soc_estimated"].iloc[-1] - est.table["soc"].iloc[-1]
    uncalibrated_drift = 1.0 * 20.0 / (3600.0 * 8.8)
    assert abs(drift) < 0.3 * uncalibrated_drift


def _estimates(bms, n_steps: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """The BMS's SoC estimates and the true SoC on a pack driven by a seeded random current."""
    from nrmm.control.base import Observation

    pack = EquivalentCircuitPack(cell=LFP_CELL_TABLES)
    state = pack.initial_state()
    bms.reset(state.soc)
    rng = np.random.default_rng(5)
    out, truth, current = [], [], 0.0
    for k in range(n_steps):
        voltage = pack.voltage_V(state, current)
        obs = Observation(
            0.01 * k, 150.0, 0.0, 0.0, 0.0, 0.5, 0.0, state.soc, voltage, current,
            state.temperature_degC, 40.0,
        )  # fmt: skip
        out.append(bms.observe(obs).soc)
        truth.append(state.soc)
        state = pack.step(state, current, 0.01)
        current = float(rng.uniform(-150.0, 150.0))
    return np.array(out), np.array(truth)


@pytest.mark.slow
def test_a_model_file_and_the_pack_level_give_the_built_in_cell_level_estimate(tmp_path):
    """The pack of identical cells scales voltage by n_s and current by 1/n_p: the EKF's
    gain scales inversely, so pack level, cell level and the same model from a file agree."""
    from dataclasses import replace

    from nrmm.battery.models.io import save_model
    from nrmm.powertrain.map_files import cell_tables_of

    plant = ecm_plant()  # the EKF on the pack's own tables: one model, three scalings
    battery, cell = plant.config.battery, plant.pack.cell
    params = BmsParameters(initial_soc_error_percent=3.0)
    built_in, truth = _estimates(make_bms(params, battery, cell, 0.01, "ekf"))
    # a model file is of a bare cell: the BMS takes the connections' drop off the voltage
    bare = cell_tables_of(replace(battery, connection_resistance_ohm=0.0))
    assert bare != cell
    path = save_model(ecm_from_cell_tables(bare, 4.4, 0.99, 1.0), tmp_path / "cell.json")
    from_file, _ = _estimates(
        make_bms(replace(params, model_file=str(path)), battery, cell, 0.01, "ekf")
    )
    pack_level, _ = _estimates(
        make_bms(replace(params, estimator_level="pack"), battery, cell, 0.01, "ekf")
    )
    np.testing.assert_allclose(from_file, built_in, atol=1e-10)
    np.testing.assert_allclose(pack_level, built_in, atol=1e-9)
    error = np.abs(built_in - truth)
    assert error[0] > 0.02 and error[300:].max() < 0.01  # started 3 %-points high, converged


@pytest.mark.slow
def test_a_resumed_bms_carries_its_estimate_into_the_next_run():
    """A shift in two runs: coulomb counting with a 1 A current offset drifts over both runs
    when the BMS resumes (offset × elapsed time / capacity), and restarts when it is reset."""
    offset = SensorChannelErrors(full_scale=200.0, offset_percent_full_scale=0.5)
    sensors = PackSensorErrors(offset, IDEAL_CHANNEL, IDEAL_CHANNEL)
    cycle = reference_cycle(1).iloc[:1000]  # 10 s
    plant = ParallelHybridPlant()
    params = BmsParameters(sensors=sensors, current_zero_calibration_s=0.0)
    errors = {}
    for resumes in (True, False):
        bms = make_bms(params, plant.config.battery, plant.pack.cell, plant.dt_s, "coulomb")
        ends: list = []
        simulate(cycle, make_strategy("hybrid-rule"), plant, bms=bms, on_repetition=ends.append)
        second = simulate(cycle, make_strategy("hybrid-rule"), plant, bms=bms,
                          initial_state=ends[-1].end_state, bms_resumes=resumes)  # fmt: skip
        errors[resumes] = second.summary["soc_estimation_final_error"]
    per_run = 1.0 * 10.0 / (3600.0 * plant.pack.capacity_Ah)  # 1 A for 10 s into the pack
    assert errors[True] == pytest.approx(2 * per_run, rel=0.05)
    assert errors[False] == pytest.approx(per_run, rel=0.05)
