"""The compiled per-sample arithmetic of the slave against the same formulas in numpy."""

import math

import numpy as np
import pytest

from nrmm.control.mpc.constraints import rate_bounds
from nrmm.control.mpc.slave_kernel import fill_state_vector, fill_window_bounds

N_C, N_Y = 25, 25


def _numpy_bounds(rates, window, free_speed, speed_min, speed_max):
    """eq. 4.44 written with numpy (the form the kernel replaces)."""
    lo_window = np.minimum(np.array(window[:2]), rates.reach_hi).ravel()
    hi_window = np.maximum(np.array(window[2:]), rates.reach_lo).ravel()
    low = np.concatenate([lo_window, speed_min - free_speed, np.full(N_Y, -np.inf)])
    high = np.concatenate([hi_window, np.full(N_Y, np.inf), speed_max - free_speed])
    return low, high


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_window_bounds_equal_the_numpy_formulas(seed):
    rng = np.random.default_rng(seed)
    rates = rate_bounds((-50.0, -200.0), (5.0, 200.0), N_C)
    window = tuple(float(v) for v in rng.normal(0.0, 300.0, 4))
    free_speed = rng.uniform(100.0, 220.0, N_Y)
    low, high = np.empty(2 * N_C + 2 * N_Y), np.empty(2 * N_C + 2 * N_Y)
    fill_window_bounds(low, high, rates.reach_lo, rates.reach_hi, free_speed, window, 110.0, 200.0)
    expected_low, expected_high = _numpy_bounds(rates, window, free_speed, 110.0, 200.0)
    np.testing.assert_array_equal(low, expected_low)
    np.testing.assert_array_equal(high, expected_high)


def test_a_nan_limit_stays_nan():
    rates = rate_bounds((-50.0, -200.0), (5.0, 200.0), N_C)
    low, high = np.empty(2 * N_C + 2 * N_Y), np.empty(2 * N_C + 2 * N_Y)
    window = (math.nan, -10.0, 10.0, math.nan)
    fill_window_bounds(
        low, high, rates.reach_lo, rates.reach_hi, np.zeros(N_Y), window, 110.0, 200.0
    )
    assert np.isnan(low[0 : 2 * N_C : 2]).all() and np.isnan(high[1 : 2 * N_C : 2]).all()
    assert np.isfinite(low[1 : 2 * N_C : 2]).all() and np.isfinite(high[0 : 2 * N_C : 2]).all()


@pytest.mark.parametrize("with_prediction", [False, True])
def test_state_vector_layout(with_prediction):
    n_p = 25
    x, x_prev = np.array([150.0, 400.0, -30.0]), np.array([149.0, 390.0, -20.0])
    predicted = np.arange(1.0, n_p) if with_prediction else np.empty(0)
    v = np.full(4 + n_p + 4, np.nan)
    fill_state_vector(v, x, x_prev, 7.0, predicted, (155.0, 12.0, -3.0))
    expected = np.concatenate(
        [x - x_prev, [x[0], 7.0], predicted if with_prediction else np.zeros(n_p - 1),
         [155.0, 12.0, -3.0, 1.0]]
    )  # fmt: skip
    np.testing.assert_array_equal(v, expected)
