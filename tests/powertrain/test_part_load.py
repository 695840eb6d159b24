"""Willans part-load model and the similarity scaling of the engine maps in normalised speed."""

import numpy as np
import pytest

from nrmm.powertrain import Engine
from nrmm.powertrain.maps import GridMap, read_package_csv
from nrmm.powertrain.parameters import EngineParameters, rpm_to_rad_s
from nrmm.powertrain.part_load import fit_willans_line, willans_fuel_map

LHV_J_G = 42780.0


@pytest.fixture(scope="module")
def engine():
    return Engine()


@pytest.fixture(scope="module")
def unscaled_speed_engine():
    """The same engine with the source speed axis (torque-only scaling)."""
    return Engine(EngineParameters(rated_speed_rad_s=rpm_to_rad_s(2180.0)))


def _source_fuel():
    table = read_package_csv("engine", "cat3126e_maps.csv")
    return GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", "fuel_g_s")


def test_fit_recovers_an_exact_willans_line():
    # synthetic map built from a known line: e = 0.30 + 0.10 x, T_loss = 60 + 40 x²
    w = np.linspace(80.0, 240.0, 17)
    t = np.linspace(0.0, 1000.0, 51)
    x = (w - w[0]) / (w[-1] - w[0])
    e, loss = 0.30 + 0.10 * x, 60.0 + 40.0 * x**2
    fuel = (w[:, None] * t[None, :] + (w * loss)[:, None]) / e[:, None] / LHV_J_G
    line = fit_willans_line(w, t, fuel, np.full(w.size, 1000.0), LHV_J_G)
    np.testing.assert_allclose(line.efficiency(w), e, rtol=1e-6)
    np.testing.assert_allclose(line.loss_torque_Nm(w), loss, rtol=1e-5)
    # per-row affine fits agree with the exact parameters too
    np.testing.assert_allclose(line.row_efficiency, e, rtol=1e-9)


def test_willans_line_reproduces_the_measured_band_within_its_scatter(engine):
    src = _source_fuel()
    s, k_t = engine.speed_scale, engine.torque_scale
    full = engine.full_load_curve(s * src.x) / k_t
    load = src.y[None, :] / full[:, None]
    band = (load >= 0.25) & (load <= 0.6)
    w, t = np.meshgrid(src.x, src.y, indexing="ij")
    model = engine.willans_line.fuel_power_W(w, t) / LHV_J_G
    rel = model[band] / src.z[band] - 1.0
    assert abs(np.mean(rel)) < 0.005  # unbiased
    assert np.sqrt(np.mean(rel**2)) < 0.03  # the map's own speed-to-speed scatter is ~2 %
    # physical: friction torque rises with speed, efficiency is a plausible indicated one
    speeds = np.linspace(src.x[0], src.x[-1], 50)
    assert np.all(np.diff(engine.willans_line.loss_torque_Nm(speeds)) >= 0)
    assert np.all(engine.willans_line.efficiency(speeds) > 0.25)
    assert np.all(engine.willans_line.efficiency(speeds) < 0.55)


def test_low_load_fuel_is_monotone_continuous_and_on_the_line_at_zero_torque(engine):
    w = np.linspace(rpm_to_rad_s(700.0), rpm_to_rad_s(2100.0), 30)
    full = engine.full_load_curve(w)
    for wi, fi in zip(w, full, strict=True):
        t = np.linspace(0.0, 0.3 * fi, 200)
        fuel = engine.fuel_rate_g_s(np.full(t.size, wi), t)
        assert np.all(np.diff(fuel) > 0), wi
    # at zero brake torque: the Willans line's friction fuel, rising with speed (the map's first
    # torque is 1 N·m of the source, held below; the continuity fade adds < 0.5 % there)
    src_w = w / engine.speed_scale
    idle = engine.fuel_rate_g_s(w, np.zeros(w.size))
    expected = engine.power_scale * engine.willans_line.fuel_power_W(src_w, 1.0) / LHV_J_G
    np.testing.assert_allclose(idle, expected, rtol=5e-3)
    assert np.all(np.diff(idle) > 0)


def test_replacement_keeps_the_measured_region_and_is_continuous_at_the_boundary():
    src = _source_fuel()
    lim = read_package_csv("engine", "cat3126e_limits.csv")
    full = np.interp(src.x, lim["speed_rad_s"], lim["max_torque_Nm"])
    line = fit_willans_line(src.x, src.y, src.z, full, LHV_J_G)
    new = willans_fuel_map(line, src.x, src.y, src.z, full, LHV_J_G, 0.25)
    measured = src.y[None, :] >= 0.25 * full[:, None]
    np.testing.assert_array_equal(new[measured], src.z[measured])
    # the step into the measured region is no larger than the map's own step there
    first = np.argmax(measured, axis=1)
    rows = np.arange(src.x.size)
    jump_in = new[rows, first] - new[rows, first - 1]
    jump_map = src.z[rows, first + 1] - src.z[rows, first]
    assert np.all(jump_in > 0)
    assert np.all(jump_in < 3.0 * np.abs(jump_map) + 1e-3)


def test_speed_transform_preserves_power_and_bsfc_at_corresponding_points(
    engine, unscaled_speed_engine
):
    ratio = engine.speed_scale / unscaled_speed_engine.speed_scale  # 2000/2180
    w_ref = np.linspace(80.0, 240.0, 25)
    frac = np.linspace(0.05, 0.95, 19)
    w_ref, frac = np.meshgrid(w_ref, frac, indexing="ij")
    t_ref = frac * unscaled_speed_engine.full_load_curve(w_ref)
    w_new, t_new = ratio * w_ref, t_ref / ratio
    np.testing.assert_allclose(w_new * t_new, w_ref * t_ref, rtol=1e-12)  # power
    np.testing.assert_allclose(
        engine.bsfc_g_kWh(w_new, t_new), unscaled_speed_engine.bsfc_g_kWh(w_ref, t_ref), rtol=1e-9
    )
    np.testing.assert_allclose(
        engine.full_load_curve(w_new), unscaled_speed_engine.full_load_curve(w_ref) / ratio
    )
    new = engine.emission_rates(w_new, t_new)
    ref = unscaled_speed_engine.emission_rates(w_ref, t_ref)
    for species in ("fuel_g_s", "nox_g_s", "hc_g_s", "co_g_s", "soot_g_s"):
        np.testing.assert_allclose(new[species], ref[species], rtol=1e-9, atol=1e-15)


def test_downspeeding_the_optimum_lies_lower_after_the_transform(engine, unscaled_speed_engine):
    w = np.linspace(rpm_to_rad_s(1000.0), rpm_to_rad_s(2000.0), 401)

    def best_speed(e, power_W):
        t = power_W / w
        bsfc = np.where(t <= e.max_torque_Nm(w), e.bsfc_g_kWh(w, t), np.inf)
        return w[np.argmin(bsfc)]

    for power_W in (60e3, 100e3, 140e3):
        before, after = best_speed(unscaled_speed_engine, power_W), best_speed(engine, power_W)
        ratio = engine.speed_scale / unscaled_speed_engine.speed_scale
        assert after == pytest.approx(ratio * before, abs=w[1] - w[0] + 1e-9)


def test_source_rated_speed_is_the_peak_power_speed_of_the_data():
    lim = read_package_csv("engine", "cat3126e_limits.csv")
    power = lim["speed_rad_s"] * lim["max_torque_Nm"]
    peak = float(lim["speed_rad_s"][power.idxmax()])
    assert EngineParameters().source_rated_speed_rad_s == pytest.approx(peak, abs=1.05)


def test_bad_rating_and_fit_band_are_refused():
    with pytest.raises(ValueError, match="rated_speed_rad_s"):
        EngineParameters(rated_speed_rad_s=-1.0)
    src = _source_fuel()
    with pytest.raises(ValueError, match="fit band"):
        fit_willans_line(src.x, src.y, src.z, np.full(src.x.size, 1000.0), LHV_J_G, (0.6, 0.2))
