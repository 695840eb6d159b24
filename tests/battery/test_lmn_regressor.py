"""The rank check names dependent regressor columns; the stability bound holds and bounds the
blended free run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.battery.models.features import relaxation_input
from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.lolimot import Lolimot
from nrmm.battery.models.regressor_rank import RankDeficientRegressor, dependent_columns, r_factor
from nrmm.battery.models.stability import (
    constrained_least_squares,
    project_l1_ball,
    project_theta,
)

DT = 0.1


def _frame(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    current = np.repeat(rng.normal(0.0, 2.0, n // 10 + 1), 10)[:n]
    voltage = np.zeros(n)
    for k in range(1, n):
        voltage[k] = 0.9 * voltage[k - 1] + 0.01 * current[k] + 0.001 * rng.standard_normal()
    return pd.DataFrame(
        {
            "time_s": np.arange(n) * DT,
            "current_A": current,
            "twice_A": 2.0 * current + 1.0,
            "relax_A": relaxation_input(current, DT, 5.0),
            "z": rng.uniform(size=n),
            "voltage_V": voltage,
        }
    )


def test_rank_check_names_an_affine_copy_of_an_input():
    inputs = [InputTerm("current_A", 1), InputTerm("twice_A", 0)]
    with pytest.raises(RankDeficientRegressor, match=r"twice_A\(k\) = .*current_A\(k\)"):
        Lolimot(inputs, ["z"], [0.5], DT, output_order=1, n_local_models=1).fit(_frame())


def test_rank_check_names_relaxation_lags_spanned_by_current_lags():
    # the third-order relaxation filter: relax(k) is a combination of relax(k-1..k-3) and
    # i(k) - i(k-1); on the normalised (offset) signals that combination leaves a constant, so
    # the last column in regressor order, the bias, is the one named
    inputs = [InputTerm("current_A", 5), InputTerm("relax_A", 3)]
    with pytest.raises(RankDeficientRegressor) as err:
        Lolimot(inputs, ["z"], [0.5], DT, output_order=1, n_local_models=1).fit(_frame())
    message = str(err.value)
    assert "1 column(s)" in message and "bias = " in message
    for column in ("relax_A(k)", "relax_A(k-3)", "current_A(k)", "current_A(k-1)"):
        assert column in message
    # three relaxation lags are independent of the current lags: the fit goes through
    ok = [InputTerm("current_A", 5), InputTerm("relax_A", 2)]
    Lolimot(ok, ["z"], [0.5], DT, output_order=1, n_local_models=1).fit(_frame())


def test_dependent_columns_returns_the_combination():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 3))
    stacked = np.column_stack([x, x[:, 0] - 2.0 * x[:, 2]])
    found = dependent_columns(r_factor([stacked[:200], stacked[200:]]), ["a", "b", "c", "d"])
    assert [name for name, _ in found] == ["d"]
    coef = dict(found[0][1])
    norms = np.linalg.norm(stacked, axis=0)
    assert coef["a"] == pytest.approx(norms[0] / norms[3], rel=1e-9)
    assert coef["c"] == pytest.approx(-2.0 * norms[2] / norms[3], rel=1e-9)
    assert "b" not in coef


@given(
    v=st.lists(st.floats(-5, 5, allow_nan=False), min_size=1, max_size=6),
    radius=st.floats(0.05, 2.0),
)
def test_l1_projection_is_the_nearest_point_of_the_ball(v, radius):
    v = np.asarray(v)
    proj = project_l1_ball(v, radius)
    assert np.abs(proj).sum() <= radius * (1 + 1e-12)
    # nearest: no random point of the ball is closer
    rng = np.random.default_rng(0)
    for _ in range(50):
        w = rng.normal(size=v.size)
        w *= rng.uniform(0, radius) / max(np.abs(w).sum(), 1e-12)
        assert np.linalg.norm(v - proj) <= np.linalg.norm(v - w) + 1e-9


@settings(deadline=None, max_examples=30)
@given(seed=st.integers(0, 10_000), bound=st.floats(0.3, 0.99))
def test_constrained_least_squares_meets_the_bound_and_its_optimality(seed, bound):
    rng = np.random.default_rng(seed)
    p, n = 6, 3
    x = rng.normal(size=(200, p))
    y = x @ np.array([1.5, -0.9, 0.4, 0.3, -0.2, 0.1]) + 0.1 * rng.normal(size=200)
    h, b = x.T @ x, x.T @ y
    theta = constrained_least_squares(h, b, n, bound)
    assert np.abs(theta[:n]).sum() <= bound + 1e-9

    def cost(t):
        return 0.5 * t @ h @ t - b @ t

    # no feasible perturbation improves on it (the problem is convex: local = global)
    for _ in range(200):
        trial = theta + 0.05 * rng.normal(size=p)
        trial[:n] = project_l1_ball(trial[:n], bound)
        assert cost(trial) >= cost(theta) - 1e-7 * abs(cost(theta))


@settings(deadline=None, max_examples=40)
@given(
    seed=st.integers(0, 10_000),
    n_models=st.integers(1, 6),
    order=st.integers(1, 5),
    bound=st.floats(0.5, 0.999),
)
def test_blended_free_run_stays_bounded_for_random_networks(seed, n_models, order, bound):
    rng = np.random.default_rng(seed)
    n = 4000
    theta = rng.normal(0.0, 3.0, size=(n_models, order + 2))
    theta = project_theta(theta, order, bound)
    lower = rng.uniform(0.0, 0.5, size=(n_models, 1))
    net = LocalModelNetwork(
        [InputTerm("u", 0)],
        ["z"],
        [rng.uniform(0.01, 1.0)],
        order,
        {"u": (0.0, 1.0), "z": (0.0, 1.0), "voltage_V": (0.0, 1.0)},
        lower,
        lower + rng.uniform(0.05, 0.5, size=(n_models, 1)),
        theta,
        DT,
    )
    u = rng.uniform(-1.0, 1.0, n)  # normalised: the exogenous part e(k) is bounded
    frame = pd.DataFrame(
        {
            "time_s": np.arange(n) * DT,
            "u": u,
            "z": rng.uniform(0.0, 1.0, n),  # validities jump at random every sample
            "voltage_V": rng.uniform(-1.0, 1.0, n),
        }
    )
    y = net.simulate(frame)
    e_max = np.abs(theta[:, order:]).sum(axis=1).max() * 1.0  # |u|, bias <= 1
    limit = max(np.abs(y[: net.max_lag]).max(), e_max / (1.0 - bound))
    assert np.isfinite(y).all()
    assert np.abs(y).max() <= limit * (1 + 1e-9)
    assert net.output_coefficient_l1().max() <= bound + 1e-12
