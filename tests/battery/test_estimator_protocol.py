"""The SoC estimator protocol: ``reset`` / ``step`` against independent references.

The EKF's steps are checked against filterpy's ``ExtendedKalmanFilter`` run on the same model
functions; coulomb counting's steps against its vectorised cumulative sum and the closed form of
its uncertainty.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.battery.estimation.base import (
    FLAG_CURRENT_MISSING,
    FLAG_TIME_IRREGULAR,
    FLAG_VOLTAGE_IMPLAUSIBLE,
    SocEstimator,
    estimate_by_steps,
)
from nrmm.battery.estimation.coulomb import CoulombCounter
from nrmm.battery.estimation.ekf import EkfSocEstimator

from .conftest import DT, synthetic_cell


@pytest.fixture(scope="module")
def ecm(cell_table):
    from nrmm.battery.models.ecm import Ecm2RcModel

    return Ecm2RcModel(soc_nodes=6).fit(cell_table.iloc[:30000])


@pytest.fixture(scope="module")
def table():
    return synthetic_cell(seed=3, duration_s=300.0)


@pytest.mark.slow
def test_estimators_implement_the_protocol(ecm):
    assert isinstance(EkfSocEstimator(ecm), SocEstimator)
    assert isinstance(CoulombCounter(2.0), SocEstimator)


@pytest.mark.slow
def test_ekf_steps_equal_filterpy_on_the_same_model(ecm, table):
    """Predict/update of every step equal filterpy's EKF given the same F, u, H(x), h(x)."""
    from filterpy.kalman import ExtendedKalmanFilter

    est = EkfSocEstimator(ecm, initial_soc_sd=0.3)
    ref = ExtendedKalmanFilter(dim_x=3, dim_z=1, dim_u=3)
    soc0, n = 0.3, 400
    i = table["current_A"].to_numpy(float)[:n]
    v = table["voltage_V"].to_numpy(float)[:n]
    temp = table["temperature_degC"].to_numpy(float)[:n]
    est.reset(soc0)
    a = est.alphas_
    d = ecm.current_delay_
    ref.x = np.array([soc0, i[0], i[0]])
    ref.P = np.diag([0.3**2, 1e-2, 1e-2])
    ref.F, ref.Q, ref.R = est.F_, est.Q, np.array([[est.R]])
    ref.B = np.eye(3)
    for k in range(n):
        out = est.step(i[k], v[k], temp[k], 0.0 if k == 0 else DT)
        i_d = i[max(k - d, 0)]
        if k > 0:
            eta = ecm.coulombic_efficiency_ if i[k] > 0.0 else 1.0
            delta = DT / (3600.0 * ecm.capacity_Ah_) * eta * i[k]
            ref.predict(u=np.array([delta, (1 - a[0]) * i_d, (1 - a[1]) * i_d]))
        tabs = est._tables_at_temperature(temp[k])

        def h(x, tabs=tabs, i_d=i_d):
            p, _ = est._tables_at(tabs, x[0])
            return np.array([p[0] + p[1] * i_d + p[2] * x[1] + p[3] * x[2]])

        def jac(x, tabs=tabs, i_d=i_d):
            p, s = est._tables_at(tabs, x[0])
            return np.array([[s[0] + s[1] * i_d + s[2] * x[1] + s[3] * x[2], p[2], p[3]]])

        assert out.voltage_hat_V == pytest.approx(h(ref.x)[0], abs=1e-9)
        ref.update(np.array([v[k]]), jac, h)
        np.testing.assert_allclose(est.x, ref.x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(est.P, ref.P, rtol=1e-8, atol=1e-14)
        assert out.soc_sd == pytest.approx(math.sqrt(ref.P[0, 0]), rel=1e-8)


@pytest.mark.slow
def test_ekf_uncertainty_shrinks_as_it_converges(ecm, table):
    traj = EkfSocEstimator(ecm, initial_soc_sd=0.5).estimate(table, soc_init=0.9)
    assert traj.soc_sd[0] < 0.5  # the first voltage update already informs the SoC
    assert traj.soc_sd[-1] < 0.1 * traj.soc_sd[0]
    error = traj.soc_internal[-1] - table["soc"].iloc[-1]
    assert abs(error) < 4.0 * traj.soc_sd[-1]  # the spread it reports covers its error


def test_coulomb_steps_equal_the_vectorised_count_and_its_closed_form_spread(table):
    counter = CoulombCounter(2.0, current_offset_A=0.01, current_offset_sd_A=0.1)
    stepped = estimate_by_steps(counter, table, 0.7)
    batch = counter.estimate(table, 0.7)
    np.testing.assert_allclose(stepped.soc_internal, batch.soc_internal, rtol=0, atol=1e-12)
    np.testing.assert_allclose(stepped.soc_sd, batch.soc_sd, rtol=1e-12)
    elapsed = table["time_s"].iloc[-1] - table["time_s"].iloc[0]
    assert batch.soc_sd[-1] == pytest.approx(0.1 * elapsed / 3600.0 / 2.0)


def test_coulomb_counter_one_hour_at_one_c():
    counter = CoulombCounter(2.0, coulombic_efficiency=1.0)
    counter.reset(1.0)
    for _ in range(3600):
        out = counter.step(-2.0, math.nan, math.nan, 1.0)
    assert out.soc_internal == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(-60.0, 30.0), st.just(math.nan), st.just(math.inf)),
            st.one_of(st.floats(2.0, 4.5), st.just(math.nan), st.just(-math.inf)),
            st.one_of(st.floats(0.0, 45.0), st.just(math.nan)),
            st.sampled_from([0.0, DT, DT, DT, 5 * DT]),
        ),
        min_size=1,
        max_size=60,
    ),
    st.floats(-1.0, 2.0),
)
def test_ekf_never_returns_nan_and_flags_what_it_skipped(ecm, samples, soc0):
    est = EkfSocEstimator(ecm)
    est.reset(soc0)
    for k, (i, v, temp, dt) in enumerate(samples):
        out = est.step(i, v, temp, dt)
        assert all(math.isfinite(x) for x in (out.soc, out.soc_internal, out.soc_sd))
        assert 0.0 <= out.soc <= 1.0
        if not math.isfinite(i) and (k == 0 or dt > 0):
            assert out.flags & FLAG_CURRENT_MISSING
        if not math.isfinite(v) and (k == 0 or dt > 0):
            assert out.flags & FLAG_VOLTAGE_IMPLAUSIBLE
        if k > 0 and dt == 0.0:
            assert out.flags & FLAG_TIME_IRREGULAR


@pytest.mark.slow
def test_bad_arguments_are_refused(ecm, table):
    with pytest.raises(ValueError, match="soc0"):
        EkfSocEstimator(ecm).reset(math.nan)
    with pytest.raises(ValueError, match="current_offset_sd_A"):
        CoulombCounter(2.0, current_offset_sd_A=-1.0)
    with pytest.raises(ValueError, match="voltage_V"):
        estimate_by_steps(CoulombCounter(2.0), table.drop(columns="voltage_V"), 0.5)
