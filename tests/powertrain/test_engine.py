"""Engine: limits, low-load treatment, motoring, soot transient factor."""

import numpy as np
import pytest

from nrmm.powertrain import Engine
from nrmm.powertrain.parameters import EngineParameters


@pytest.fixture(scope="module")
def engine():
    return Engine()


def test_power_never_exceeds_the_limit(engine):
    w = np.linspace(73.3, 251.3, 400)
    assert np.all(engine.max_torque_Nm(w) * w <= 215e3 * (1 + 1e-12))
    # and the limit is reached in the upper speed range
    assert np.max(engine.max_torque_Nm(w) * w) == pytest.approx(215e3)


def test_scalar_limits_match_vector_limits(engine):
    for w in (70.0, 104.7, 150.3, 230.0, 260.0):
        t_min, t_max = engine.torque_limits_scalar(w)
        assert t_max == pytest.approx(float(engine.max_torque_Nm(w)))
        assert t_min == pytest.approx(float(engine.min_torque_Nm(w)))
        assert t_min < 0 < t_max


def test_low_load_emission_index_is_bounded_by_measured_region(engine):
    w = np.full(50, 130.0)
    full = engine.full_load_curve(w)
    t_low = np.linspace(0.01, 0.24, 50) * full
    t_meas = np.linspace(0.25, 1.0, 50) * full
    for species in ("hc_g_s", "nox_g_s", "co_g_s"):
        low = engine.emission_rates(w, t_low)
        meas = engine.emission_rates(w, t_meas)
        index_low = low[species] / low["fuel_g_s"]
        # bound: the largest grid-row index in the measured region at the neighbouring speeds
        assert np.max(index_low) <= 1.02 * np.max(meas[species] / meas["fuel_g_s"]) + 1e-12
    # the raw map is implausible there (HC exceeds fuel near zero torque); ours is not
    raw_hc = engine.raw_maps["hc"](73.3, 1.41)
    assert raw_hc > 0.5 * engine.raw_maps["fuel"](73.3, 1.41)
    assert engine.emission_rates(np.array([73.3]), np.array([1.41]))["hc_g_s"][0] < 0.05 * raw_hc


def test_fuel_falls_to_zero_at_the_motoring_torque(engine):
    w = np.array([120.0, 180.0])
    t_min = engine.min_torque_Nm(w)
    np.testing.assert_allclose(engine.fuel_rate_g_s(w, t_min), 0.0, atol=1e-15)
    np.testing.assert_allclose(engine.fuel_rate_g_s(w, t_min - 50), 0.0, atol=1e-15)
    half = engine.fuel_rate_g_s(w, 0.5 * t_min)
    np.testing.assert_allclose(half, 0.5 * engine.fuel_rate_g_s(w, np.zeros(2)), rtol=1e-12)


def test_soot_transient_factor(engine):
    w = np.full(3, 150.0)
    t = np.full(3, 800.0)
    rate = np.array([-2000.0, 0.0, 1000.0])
    qs = engine.emission_rates(w, t)["soot_g_s"]
    tr = engine.emission_rates(w, t, rate)["soot_g_s"]
    np.testing.assert_allclose(tr / qs, [1.0, 1.0, 2.0], rtol=1e-12)
    tr2 = engine.emission_rates(w, t, rate, soot_transient_gain=0.5)["soot_g_s"]
    np.testing.assert_allclose(tr2 / qs, [1.0, 1.0, 1.5], rtol=1e-12)
    with pytest.raises(ValueError, match="soot_transient_gain"):
        engine.emission_rates(w, t, rate, soot_transient_gain=-1)


def test_bsfc_is_plausible(engine):
    w = np.linspace(110, 220, 12)
    t = 0.8 * engine.max_torque_Nm(w)
    bsfc = engine.bsfc_g_kWh(w, t)
    assert np.all((bsfc > 190) & (bsfc < 260))
    eta = engine.efficiency(w, t)
    np.testing.assert_allclose(eta, 3.6e6 / (bsfc * 42780.0))


def test_stall_speed(engine):
    assert engine.is_stalled(60.0)
    assert not engine.is_stalled(70.0)
    with pytest.raises(ValueError, match="dt_s"):
        Engine(EngineParameters()).lag_coefficient(0.0)
