"""Bayesian short-term load prediction (eq. 4.75-4.78): hand-computed posteriors, fall-backs."""

import numpy as np
import pandas as pd
import pytest

from nrmm.control import BayesianLoadPredictor
from nrmm.control.forecast.bayesian import incremental_trajectory
from nrmm.cycles import generate_cycle

# k:        0  1  2  3   4   5   6  7  8   9
ALPHA = [0, 0, 1, 1, 1, 0, 0, 1, 1, 0]
LOAD = [0, 0, 0, 10, 10, 10, 0, 0, 10, 0]
SPEED = [0] * 9 + [1]  # class 1 of |driving speed| occurs only in the last row (never an input)


@pytest.fixture
def tiny():
    return pd.DataFrame(
        {
            "time_s": np.arange(10) * 0.01,
            "load_power_W": LOAD,
            "accelerator": ALPHA,
            "driving_speed_m_s": SPEED,
        },
        dtype=float,
    )


def _fit(table, **kw):
    args = dict(n_input_classes=(2, 2, 2, 1), n_output_classes=2, horizon=1, laplace=0.0)
    args.update(kw)
    return BayesianLoadPredictor(**args).fit(table)


def test_joint_posterior_equals_bayes_rule_by_hand(tiny):
    # h = 1 pairs (config at k -> class of P(k+1)), config = (alpha, load):
    # (0,0)->0,0,0  (1,0)->1,1  (1,1)->1,1,0  (0,1)->0;  prior: 5/9, 4/9
    # P(ψ|α=1,P=10) = P(Φ|ψ)P(ψ)/P(Φ): ψ0: 1/5*5/9, ψ1: 2/4*4/9 -> [1/3, 2/3]
    lp = _fit(tiny, min_joint_count=1)
    np.testing.assert_allclose(lp.posterior([1.0, 0.0, 10.0, 0.0], 1), [1 / 3, 2 / 3])
    np.testing.assert_allclose(lp.posterior([0.0, 0.0, 0.0, 0.0], 1), [1.0, 0.0])


def test_rare_configuration_uses_factored_likelihoods_by_hand(tiny):
    # (1,1) was seen 3 times < 4: naive Bayes. P(α=1|ψ0)=1/5, P(α=1|ψ1)=4/4,
    # P(P=10|ψ0)=2/5, P(P=10|ψ1)=2/4 -> ψ0: 5/9*1/5*2/5 = 2/45, ψ1: 4/9*1*1/2 = 10/45
    lp = _fit(tiny, min_joint_count=4)
    np.testing.assert_allclose(lp.posterior([1.0, 0.0, 10.0, 0.0], 1), [1 / 6, 5 / 6])


def test_unseen_configuration_gets_the_prior(tiny):
    lp = _fit(tiny, min_joint_count=1)
    np.testing.assert_allclose(lp.posterior([1.0, 1.0, 10.0, 0.0], 1), [5 / 9, 4 / 9])


def test_trajectory_values_max_and_mean(tiny):
    lp = _fit(tiny, min_joint_count=1)
    row = pd.DataFrame({"load_power_W": [10.0], "accelerator": [1.0], "driving_speed_m_s": [0.0]})
    assert lp.predict(row)[0, 0] == 10.0  # MAP class 1, its upper edge
    quiet = pd.DataFrame({"load_power_W": [0.0], "accelerator": [0.0], "driving_speed_m_s": [0.0]})
    assert lp.predict(quiet)[0, 0] == 5.0  # class 0 = [0, 5): upper edge 5
    assert _fit(tiny, min_joint_count=1, representative="mean").predict(quiet)[0, 0] == 0.0
    expected = _fit(tiny, min_joint_count=1, representative="expected").predict(row)[0, 0]
    assert expected == pytest.approx(1 / 3 * 0.0 + 2 / 3 * 10.0)


def test_incremental_trajectory_eq_4_77():
    np.testing.assert_allclose(
        incremental_trajectory(np.array([5.0, 7.0, 4.0]), 3.0), [2.0, 2.0, -3.0]
    )


@pytest.mark.slow
def test_online_prediction_equals_the_table_prediction():
    train = generate_cycle("y", 300.0, seed=1)
    test = generate_cycle("y", 60.0, seed=2)
    lp = BayesianLoadPredictor().fit(train)
    table = lp.predict(test)
    state = lp.initial_state(test["load_power_W"].iloc[0])
    acc, v = test["accelerator"].to_numpy(), np.abs(test["driving_speed_m_s"].to_numpy())
    load = test["load_power_W"].to_numpy()
    for k in range(600):
        state, z = lp.predict_step(state, acc[k], v[k], load[k])
        if k >= 2:  # Δ² needs two samples of history
            np.testing.assert_array_equal(z, table[k])
    assert table.shape == (len(test), 25)


def test_bad_input_names_expected_and_got(tiny):
    with pytest.raises(ValueError, match="representative: expected 'max', 'mean' or 'expected'"):
        _fit(tiny, representative="median")
    with pytest.raises(ValueError, match="expected column 'accelerator'"):
        BayesianLoadPredictor().fit(tiny.drop(columns=["accelerator"]))
    with pytest.raises(ValueError, match="expected more than 27 rows"):
        BayesianLoadPredictor().fit(tiny)
