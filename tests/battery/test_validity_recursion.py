"""Validity functions sum to 1 everywhere; the chunked recursion equals the plain loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.battery.models.recursion import solve_ltv_recursion, solve_ltv_recursion_loop
from nrmm.battery.models.validity import validity


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_models=st.integers(1, 12),
    n_dims=st.integers(1, 4),
    k_sigma=st.floats(0.01, 2.0),
    spread=st.floats(0.0, 50.0),
)
@pytest.mark.slow
def test_validities_sum_to_one_everywhere(seed, n_models, n_dims, k_sigma, spread):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(0.0, 0.9, (n_models, n_dims))
    upper = lower + rng.uniform(1e-3, 0.5, (n_models, n_dims))
    z = rng.uniform(-spread, 1.0 + spread, (200, n_dims))  # far outside too: μ underflows
    phi = validity(z, lower, upper, np.full(n_dims, k_sigma))
    assert np.all(np.isfinite(phi))
    assert np.all(phi >= 0.0)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, rtol=0, atol=1e-12)


def test_validity_is_sharp_at_small_k_sigma():
    lower, upper = np.array([[0.0], [0.5]]), np.array([[0.5], [1.0]])
    phi = validity(np.array([[0.0], [1.0]]), lower, upper, np.array([0.05]))
    np.testing.assert_allclose(phi, [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)


@pytest.mark.parametrize("chunk", [None, 5, 7, 64, 5000])
def test_chunked_recursion_equals_loop(chunk):
    rng = np.random.default_rng(1)
    n_samples, order = 3000, 5
    a = np.array([1.3, -0.5, 0.1, 0.05, -0.02]) + 0.02 * rng.standard_normal((n_samples, order))
    e = rng.standard_normal(n_samples)
    y_init = rng.standard_normal(8)
    fast = solve_ltv_recursion(a, e, y_init, chunk=chunk)
    slow = solve_ltv_recursion_loop(a, e, y_init)
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-10)


def test_recursion_rejects_short_initial_state():
    with pytest.raises(ValueError, match="initial outputs"):
        solve_ltv_recursion(np.zeros((10, 3)), np.zeros(10), np.zeros(2))
