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


def test_unseen_configuration_gets_the_prior_as_posterior_but_persistence_as_prediction(tiny):
    lp = _fit(tiny, min_joint_count=1)
    np.testing.assert_allclose(lp.posterior([1.0, 1.0, 10.0, 0.0], 1), [5 / 9, 4 / 9])
    row = pd.DataFrame({"load_power_W": [10.0], "accelerator": [1.0], "driving_speed_m_s": [1.0]})
    assert lp.predict(row)[0, 0] == 10.0  # the measured load, not the prior's class (5.0)
    assert not lp.trusted(row)[0, 0]


def test_unseen_configuration_is_never_worse_than_persistence():
    # training: a y-cycle session; test: a steady 140 kW phase at zero accelerator and the
    # largest driving speed, a combination the session never shows
    train = generate_cycle("y", 300.0, seed=1)
    lp = BayesianLoadPredictor().fit(train)
    n = 200
    phase = pd.DataFrame(
        {
            "load_power_W": np.full(n, 140e3),
            "accelerator": np.zeros(n),
            "driving_speed_m_s": np.full(n, train["driving_speed_m_s"].abs().max()),
        }
    )
    config = lp._config(lp.features(phase))
    assert np.all(lp.joint_counts_[:, config].sum(axis=2) == 0)  # really unseen
    z = lp.predict(phase)
    future = phase["load_power_W"].to_numpy()
    for h in range(1, lp.horizon + 1):
        err_lp = np.abs(z[: n - h, h - 1] - future[h:])
        err_persistence = np.abs(future[: n - h] - future[h:])
        assert np.all(err_lp <= err_persistence + 1e-9)
    # the prior would have been far off: the fallback matters here
    prior_class = np.argmax(lp.prior_counts_[0])
    assert abs(lp.class_values_[0, prior_class] - 140e3) > 30e3


def test_prediction_without_confidence_falls_back_to_persistence():
    # one configuration followed 20 times by the lowest and 21 times by the highest of 4 classes:
    # the mass within one class of the most probable class (the highest) is 21/41
    load = [0.0, 30.0] * 20 + [0.0, 30.0]
    alpha = [0.0] * len(load)
    table = pd.DataFrame(
        {
            "time_s": np.arange(len(load)) * 0.01,
            "load_power_W": load,
            "accelerator": alpha,
            "driving_speed_m_s": 0.0,
        }
    )
    args = dict(n_input_classes=(1, 1, 1, 1), n_output_classes=4, horizon=1, laplace=0.0)
    row = pd.DataFrame({"load_power_W": [12.0], "accelerator": [0.0], "driving_speed_m_s": [0.0]})
    confident = BayesianLoadPredictor(min_confidence=0.4, **args).fit(table)
    assert confident.confidence_[0, 0] == pytest.approx(21 / 41)
    assert confident.predict(row)[0, 0] == 30.0  # the most probable class's upper edge
    doubtful = BayesianLoadPredictor(min_confidence=0.6, **args).fit(table)
    assert doubtful.predict(row)[0, 0] == 12.0  # the measured load
    state = doubtful.initial_state(12.0)
    _, z = doubtful.predict_step(state, 0.0, 0.0, 12.0)
    assert z[0] == 12.0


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
    with pytest.raises(ValueError, match=r"min_confidence: expected a probability in 0\.\.1"):
        _fit(tiny, min_confidence=1.5)
