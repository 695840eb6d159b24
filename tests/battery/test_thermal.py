"""Lumped thermal model (eq. 2.24): exact discretisation, identification, the LMN's R_int."""

from __future__ import annotations

import numpy as np
import pytest

from nrmm.battery.models.thermal import ThermalModel, fit_thermal, lmn_internal_resistance

CELL_B = ThermalModel(833.34, 3.686)  # the dissertation's Cell B


def _record(seed=0, n=30000, dt=1.0):
    rng = np.random.default_rng(seed)
    current = np.repeat(rng.choice([-60.0, -30.0, 0.0, 30.0, 60.0], n // 120 + 1), 120)[:n]
    r_int = 0.01 + 0.005 * rng.uniform(size=n)
    ambient = 25.0 + 2.0 * np.sin(np.arange(n) * dt / 5000.0)
    return dt, current, r_int, ambient, rng


def test_constant_heating_reaches_the_analytic_steady_state_and_time_constant():
    n, dt = 20000, 0.5
    i, r = np.full(n, 20.0), np.full(n, 0.01)
    theta = CELL_B.simulate(dt, i, 20.0, r)
    rise = 20.0**2 * 0.01 / CELL_B.heat_transfer_W_K
    t = np.arange(n) * dt
    expected = 20.0 + rise * (1.0 - np.exp(-t / CELL_B.time_constant_s))
    np.testing.assert_allclose(theta, expected, atol=1e-9)


def test_closed_loop_resistance_equals_the_open_loop_one_for_the_same_values():
    dt, i, r, amb, _ = _record(n=2000)
    open_loop = CELL_B.simulate(dt, i, amb, r, initial_degC=30.0)
    closed = CELL_B.simulate(dt, i, amb, lambda theta, k: r[k], initial_degC=30.0)
    np.testing.assert_allclose(closed, open_loop, atol=1e-12)
    assert open_loop[0] == 30.0


def test_fit_recovers_known_heat_capacity_and_transfer_from_noisy_data():
    dt, i, r, amb, rng = _record()
    theta = CELL_B.simulate(dt, i, amb, r, initial_degC=26.0)
    assert np.ptp(theta) > 3.0
    fitted = fit_thermal(dt, i, theta + rng.normal(0.0, 0.05, i.size), amb, r)
    assert fitted.heat_capacity_J_K == pytest.approx(833.34, rel=0.02)
    assert fitted.heat_transfer_W_K == pytest.approx(3.686, rel=0.02)
    assert fitted.fit_info["rmse_K"] == pytest.approx(0.05, rel=0.1)
    exact = fit_thermal(dt, i, theta, amb, r)
    assert exact.heat_capacity_J_K == pytest.approx(833.34, rel=1e-6)
    assert exact.heat_transfer_W_K == pytest.approx(3.686, rel=1e-6)


def test_bad_inputs_are_rejected():
    with pytest.raises(ValueError, match="c_p > 0"):
        ThermalModel(0.0, 1.0)
    with pytest.raises(ValueError, match="heating"):
        fit_thermal(1.0, np.zeros(10), np.full(10, 25.0), 25.0, 0.01)
    with pytest.raises(ValueError, match="finite"):
        CELL_B.simulate(1.0, [1.0, np.nan], 25.0, 0.01)


@pytest.mark.slow
def test_lmn_internal_resistance_matches_the_synthetic_cell(cell_table):
    from nrmm.battery.models.cell import LmnCellModel

    from .test_observers import STRUCTURE

    model = LmnCellModel(STRUCTURE).fit(cell_table)
    r = lmn_internal_resistance(model, [0.5, 0.5], 25.0, [-5.0, 5.0])
    np.testing.assert_allclose(r, 0.035, rtol=0.1)  # R0 25 mΩ + RC 10 mΩ (steady state)
