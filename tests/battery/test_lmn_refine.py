"""Output-error refinement: analytic sensitivities, monotone training error, two-stage recovery."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.lolimot import Lolimot
from nrmm.battery.models.refine import OutputErrorRefinement, _Record, free_run_sse, sensitivities

DT = 0.1


def _network(theta, lower=((0.0,), (0.5,)), upper=((0.5,), (1.0,))):
    return LocalModelNetwork(
        [InputTerm("u", 1)],
        ["z"],
        [0.4],
        2,
        {"u": (-3.0, 3.0), "z": (0.0, 1.0), "voltage_V": (-5.0, 5.0)},
        np.array(lower),
        np.array(upper),
        np.asarray(theta, float),
        DT,
    )


def _frame(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return pd.DataFrame(
        {
            "time_s": np.arange(n) * DT,
            "u": rng.uniform(-3, 3, n),
            "z": np.linspace(0.0, 1.0, n),
            "voltage_V": rng.normal(0.0, 1.0, n),
        }
    )


def test_sensitivities_equal_central_differences():
    theta = np.array([[0.6, 0.2, 0.3, -0.1, 0.05], [0.4, -0.3, 0.1, 0.2, -0.02]])
    net = _network(theta)
    rec = _Record.of(net, _frame())
    jac = sensitivities(rec, theta, 2)
    step = 1e-6
    numeric = np.empty_like(jac)
    for c in range(theta.size):
        plus, minus = theta.copy().reshape(-1), theta.copy().reshape(-1)
        plus[c] += step
        minus[c] -= step
        y_p, _ = rec.simulate(plus.reshape(theta.shape), 2)
        y_m, _ = rec.simulate(minus.reshape(theta.shape), 2)
        numeric[:, c] = (y_p - y_m)[rec.lag :] / (2 * step)
    np.testing.assert_allclose(jac, numeric, rtol=1e-5, atol=1e-8)


def _two_region_system(n_samples=30_000, seed=1, noise=0.0):
    """A second-order piecewise ARX with an output disturbance: the one-step fit is biased."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1, 1, n_samples // 20 + 1), 20)[:n_samples]
    z = 0.5 + 0.5 * np.sin(np.arange(n_samples) * 2 * np.pi / 7000.0)
    regions = (z > 0.5).astype(int)
    params = np.array([[0.5, 0.2, 0.4, 0.1], [0.3, 0.3, -0.6, 0.3]])
    x = np.zeros(n_samples)
    for k in range(2, n_samples):
        a1, a2, b, c = params[regions[k]]
        x[k] = a1 * x[k - 1] + a2 * x[k - 2] + b * u[k] + c
    y = x + noise * rng.standard_normal(n_samples)  # output error: biases the ARX fit
    return pd.DataFrame({"time_s": np.arange(n_samples) * DT, "u": u, "z": z, "voltage_V": y})


def _lolimot(bound=None):
    return Lolimot(
        [InputTerm("u", 0)],
        ["z"],
        [0.02],
        DT,
        output_order=2,
        n_local_models=2,
        initial_cuts={"z": (0.5,)},
        stability_bound=bound,
    )


def test_two_stage_fit_recovers_piecewise_arx_better_than_stage_one():
    train, check = _two_region_system(noise=0.2), _two_region_system(seed=2, noise=0.2)
    clean = _two_region_system(seed=3, noise=0.0)
    stage1 = _lolimot().fit(train).network_
    refined = OutputErrorRefinement(max_iterations=15).fit(stage1, [train], [check]).network_

    def free_run_rmse(net):
        err = net.simulate(clean) - clean["voltage_V"].to_numpy()
        return float(np.sqrt(np.mean(err[2:] ** 2)))

    assert free_run_rmse(refined) < 0.5 * free_run_rmse(stage1)
    assert free_run_rmse(refined) < 0.02
    # the output coefficients are unit-free: their sums (the DC feedback) of the two regions
    order = np.argsort(refined.lower[:, 0])
    np.testing.assert_allclose(refined.theta[order, :2].sum(axis=1), [0.7, 0.6], atol=0.03)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refinement_never_raises_the_training_free_run_error(seed):
    train = _two_region_system(n_samples=6000, seed=seed, noise=0.2)
    check = _two_region_system(n_samples=3000, seed=seed + 10, noise=0.2)
    stage1 = _lolimot(bound=0.95).fit(train).network_
    refinement = OutputErrorRefinement(stability_bound=0.95, max_iterations=8).fit(
        stage1, [train], [check]
    )
    recs = [_Record.of(stage1, train)]
    before = free_run_sse(recs, stage1.theta, 2)
    after = free_run_sse(recs, refinement.network_.theta, 2)
    assert after <= before
    assert refinement.network_.output_coefficient_l1().max() <= 0.95 + 1e-12
    rmses = [h["train_rmse_V"] for h in refinement.history_]
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(rmses))
