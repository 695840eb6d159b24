"""LMN and LOLIMOT against independent expectations (OLS ARX, a known piecewise system)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.lolimot import Lolimot

DT = 0.1


def _piecewise_system(n_samples=40_000, seed=0):
    """y(k) = a y(k-1) + b u(k) + c with (a, b, c) switching at z = 1 and z = 2."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n_samples)
    z = np.linspace(0.0, 4.0, n_samples)
    w = rng.uniform(0.0, 1.0, n_samples)  # a second partition variable with no effect
    region = np.digitize(z, [1.0, 2.0])
    params = np.array([[0.9, 0.5, 1.0], [0.8, 1.0, 2.0], [0.7, -0.5, 3.0]])[region]
    y = np.zeros(n_samples)
    for k in range(1, n_samples):
        a, b, c = params[k]
        y[k] = a * y[k - 1] + b * u[k] + c
    return pd.DataFrame(
        {"time_s": np.arange(n_samples) * DT, "u": u, "z": z, "w": w, "voltage_V": y}
    )


def test_single_local_model_equals_least_squares_arx():
    rng = np.random.default_rng(3)
    n = 5000
    u1, u2 = rng.standard_normal(n), rng.standard_normal(n)
    y = np.zeros(n)
    for k in range(3, n):
        y[k] = (
            1.2 * y[k - 1] - 0.4 * y[k - 2] + 0.3 * u1[k - 1] - 0.2 * u1[k - 2] + 0.7 * u2[k] + 0.1
        )
    y += 1e-3 * rng.standard_normal(n)
    frame = pd.DataFrame(
        {"time_s": np.arange(n) * DT, "u1": u1, "u2": u2, "voltage_V": y, "p": rng.uniform(size=n)}
    )
    inputs = [InputTerm("u1", 1, delay=1), InputTerm("u2", 0)]
    net = (
        Lolimot(inputs, ["p"], [0.5], DT, output_order=2, n_local_models=1, regularization=0.0)
        .fit(frame)
        .network_
    )
    # independent OLS ARX in physical units on the same regressor
    k = np.arange(2, n)
    x = np.column_stack([y[k - 1], y[k - 2], u1[k - 1], u1[k - 2], u2[k], np.ones(k.size)])
    theta_ols = np.linalg.lstsq(x, y[k], rcond=None)[0]
    one_step = net.predict(frame)
    np.testing.assert_allclose(one_step[2:], x @ theta_ols, atol=1e-7)
    np.testing.assert_allclose(theta_ols[:5], [1.2, -0.4, 0.3, -0.2, 0.7], atol=0.02)


def test_simulate_feeds_back_the_output():
    frame = _piecewise_system(3000)
    net = LocalModelNetwork(
        [InputTerm("u", 0)],
        ["z"],
        [0.1],
        1,
        {"u": (0.0, 1.0), "z": (0.0, 1.0), "voltage_V": (0.0, 1.0)},
        np.array([[0.0]]),
        np.array([[1.0]]),
        np.array([[0.5, 1.0, 0.2]]),
        DT,
    )
    y = net.simulate(frame)
    u = frame["u"].to_numpy()
    expected = np.empty_like(y)
    expected[0] = frame["voltage_V"].iloc[0]
    for k in range(1, y.size):
        expected[k] = 0.5 * expected[k - 1] + u[k] + 0.2
    np.testing.assert_allclose(y, expected, atol=1e-12)
    # two steps ahead from measured outputs, by hand
    ym = frame["voltage_V"].to_numpy()
    p2 = net.predict(frame, steps_ahead=2)
    by_hand = 0.5 * (0.5 * ym[:-2] + u[1:-1] + 0.2) + u[2:] + 0.2
    np.testing.assert_allclose(p2[2:], by_hand, atol=1e-12)


@pytest.mark.slow
def test_lolimot_recovers_piecewise_system_and_splits():
    frame = _piecewise_system()
    est = Lolimot(
        [InputTerm("u", 0)], ["z", "w"], [0.05, 0.05], DT, output_order=1, n_local_models=3
    ).fit(frame)
    assert sorted(s["at"] for s in est.splits_) == pytest.approx([1.0, 2.0])
    assert all(s["column"] == "z" for s in est.splits_)
    net = est.network_
    order = np.argsort(net.lower[:, 0])
    np.testing.assert_allclose(net.theta[order, 0], [0.9, 0.8, 0.7], atol=0.01)
    assert est.history_[-1]["one_step_rmse_V"] < 0.1 * est.history_[0]["one_step_rmse_V"]
    assert est.history_[-1]["free_run_rmse_V"] is not None


@pytest.mark.slow
def test_forbidden_dimensions_are_never_split_and_prepartitions_kept():
    frame = _piecewise_system(20_000)
    est = Lolimot(
        [InputTerm("u", 0)],
        ["z", "w"],
        [0.3, 0.3],
        DT,
        output_order=1,
        n_local_models=8,
        initial_cuts={"w": (0.5,)},
        initial_partitions={"z": 2},
        split_columns=["w"],
    ).fit(frame)
    net = est.network_
    assert net.n_local_models == 8
    assert all(s["column"] == "w" for s in est.splits_)
    w_cut = net.normalise("w", np.array([0.5]))[0]
    for lo, up in zip(net.lower, net.upper, strict=True):
        assert (lo[0], up[0]) in ((0.0, 0.5), (0.5, 1.0))  # z: the two initial halves, unsplit
        assert up[1] <= w_cut + 1e-12 or lo[1] >= w_cut - 1e-12  # inside one initial w cell


def test_free_run_selection_runs():
    frame = _piecewise_system(8000)
    est = Lolimot(
        [InputTerm("u", 0)],
        ["z"],
        [0.05],
        DT,
        output_order=1,
        n_local_models=3,
        selection="free-run",
    ).fit(frame)
    assert est.network_.n_local_models == 3


def test_model_refuses_other_rates_and_missing_inputs():
    frame = _piecewise_system(2000)
    net = (
        Lolimot([InputTerm("u", 0)], ["z"], [0.5], DT, output_order=1, n_local_models=1)
        .fit(frame)
        .network_
    )
    other = frame.assign(time_s=frame["time_s"] * 0.1)
    with pytest.raises(ValueError, match=r"dt_s = 0\.1 s"):
        net.simulate(other)
    with pytest.raises(ValueError, match=r"needs column\(s\) \['u'\]"):
        net.simulate(frame.drop(columns="u"))
    with pytest.raises(ValueError, match=r"dt_s = 0\.1 s"):
        Lolimot([InputTerm("u", 0)], ["z"], [0.5], 0.1).fit(other)


def test_bad_hyperparameters_are_rejected():
    frame = _piecewise_system(2000)
    with pytest.raises(ValueError, match="selection"):
        Lolimot([InputTerm("u", 0)], ["z"], [0.5], DT, selection="best").fit(frame)
    with pytest.raises(ValueError, match="k_sigma"):
        Lolimot([InputTerm("u", 0)], ["z"], [0.5, 0.5], DT).fit(frame)
    with pytest.raises(ValueError, match="initial_cuts"):
        Lolimot([InputTerm("u", 0)], ["z"], [0.5], DT, initial_cuts={"z": (9.0,)}).fit(frame)


def test_local_spectral_radii_are_the_pole_magnitudes():
    """y(k) = 1.5 y(k-1) - 0.56 y(k-2): poles 0.8 and 0.7; y(k) = 1.1 y(k-1): pole 1.1."""
    scalers = {"u": (0.0, 1.0), "z": (0.0, 1.0), "voltage_V": (0.0, 1.0)}
    theta = np.array([[1.5, -0.56, 1.0, 0.0], [1.1, 0.0, 1.0, 0.0]])
    net = LocalModelNetwork(
        [InputTerm("u", 0)],
        ["z"],
        [0.1],
        2,
        scalers,
        np.array([[0.0], [0.5]]),
        np.array([[0.5], [1.0]]),
        theta,
        DT,
    )
    np.testing.assert_allclose(net.local_spectral_radii(), [0.8, 1.1], rtol=1e-9)


@pytest.mark.parametrize(("a1", "diverges"), [(0.8, False), (1.05, True)])
def test_radius_above_one_means_the_free_run_diverges(a1, diverges):
    scalers = {"u": (0.0, 1.0), "z": (0.0, 1.0), "voltage_V": (0.0, 1.0)}
    net = LocalModelNetwork(
        [InputTerm("u", 0)], ["z"], [0.1], 1, scalers,
        np.array([[0.0]]), np.array([[1.0]]), np.array([[a1, 0.01, 0.0]]), DT,
    )  # fmt: skip
    assert (net.local_spectral_radii()[0] >= 1.0) == diverges
    y = net.simulate(_piecewise_system(600))
    assert (np.abs(y[-1]) > 1e3) == diverges
