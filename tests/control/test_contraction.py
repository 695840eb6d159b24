"""The outer loop's contraction estimate (eq. 4.72-4.74) against affine maps of known L."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.control.mpc.contraction import contraction_ratios, lipschitz_estimate
from nrmm.control.mpc.master import (
    MasterContext,
    MasterMeasurement,
    MasterMpcParameters,
    master_step,
)
from nrmm.control.mpc.qp import make_qp_solver
from nrmm.powertrain import ParallelHybridPlant


def _step_norms(matrix: np.ndarray, offset: np.ndarray, x0: np.ndarray, n: int) -> list[float]:
    """‖X_k − X_{k−1}‖₂ of the fixed-point iteration X_k = A X_{k−1} + b."""
    norms, x = [], x0
    for _ in range(n):
        x_new = matrix @ x + offset
        norms.append(float(np.linalg.norm(x_new - x)))
        x = x_new
    return norms


@given(
    lipschitz=st.floats(0.05, 0.95),
    seed=st.integers(0, 10_000),
    dim=st.integers(2, 8),
)
@settings(max_examples=40, deadline=None)
def test_a_scaled_rotation_gives_its_constant_at_every_step(lipschitz, seed, dim):
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.normal(size=(dim, dim)))  # orthogonal: ‖Q v‖ = ‖v‖
    norms = _step_norms(lipschitz * rotation, rng.normal(size=dim), rng.normal(size=dim), 6)
    np.testing.assert_allclose(contraction_ratios(norms), lipschitz, rtol=1e-9)
    assert lipschitz_estimate(norms) == pytest.approx(lipschitz, rel=1e-9)


@given(seed=st.integers(0, 10_000), dim=st.integers(2, 8))
@settings(max_examples=40, deadline=None)
def test_the_estimate_never_exceeds_the_spectral_norm(seed, dim):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(dim, dim))
    matrix *= 0.9 / np.linalg.norm(matrix, 2)  # ‖A‖₂ = 0.9: a contraction, not normal
    norms = _step_norms(matrix, rng.normal(size=dim), rng.normal(size=dim), 8)
    assert lipschitz_estimate(norms) <= 0.9 + 1e-12


def test_an_expanding_map_is_seen_as_one():
    norms = _step_norms(np.array([[1.5]]), np.array([1.0]), np.array([0.0]), 4)
    assert lipschitz_estimate(norms) == pytest.approx(1.5)


def test_too_few_steps_and_an_exact_fixed_point():
    assert math.isnan(lipschitz_estimate([3.0]))
    assert math.isnan(lipschitz_estimate([]))
    assert list(contraction_ratios([2.0, 0.0, 0.0])) == [0.0]  # 0/0 after the fixed point
    with pytest.raises(ValueError, match="step_norms"):
        contraction_ratios([1.0, -1.0])


def test_a_master_step_records_one_norm_per_outer_iteration():
    params = MasterMpcParameters(outer_iterations=6, outer_tolerance_W=1e-9)
    ctx = MasterContext.build(params, ParallelHybridPlant())
    meas = MasterMeasurement(0.45, 630.0, 25.0, 140.0, 400.0, 80e3, 104.7, 140.0, 0.0, 630.0, 0.0)
    load = np.full(params.n_p, 80e3)
    _plan, status = master_step(ctx, make_qp_solver("daqp"), None, meas, load, 0.0)
    assert status.status == "solved"
    norms = status.outer_step_norms_W
    assert len(norms) == status.outer_iterations
    assert norms[-1] >= status.delta_power_W - 1e-9  # the 2-norm bounds the max-norm
    inner = status.inner_step_norms_V  # the voltage relaxation's passes, per outer iteration
    assert len(inner) == status.outer_iterations
    assert sum(len(passes) for passes in inner) == status.inner_iterations
    assert all(n >= 0.0 for passes in inner for n in passes)
    broken = meas._replace(soc=math.nan)
    _plan, fallback = master_step(ctx, make_qp_solver("daqp"), None, broken, load, 0.0)
    assert fallback.fallback and fallback.outer_step_norms_W == ()  # no iterations to report
