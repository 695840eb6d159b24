"""The fuzzy observer's hand-over from the start-up gain to the local gains, its bounded state.

References: the scalar Kalman filter written out by hand (one local model with a linear OCV:
``A = 1``, ``C = c``; the Riccati recursion, the closed-form DARE of its steady state), the
ablation with the mean gain (identical until the hand-over, different after it), the box
``[-m, 1 + m]`` of the SoC state on a rest at full charge.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.estimation.base import estimate_by_steps
from nrmm.battery.estimation.fuzzy import FuzzySocObserver, ProcessNoise
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.lmn import OUTPUT_COLUMN

from .conftest import DT, synthetic_cell
from .test_fuzzy_stream import NO_FEEDBACK, curved_cell

Q_SOC, R_NORM, SD0, RATIO = 1e-9, 1e-4, 0.3, 2.0


@pytest.fixture(scope="module")
def linear_model():
    """One local model on the synthetic cell: its OCV is linear, so the SoC row is ``y = c s``."""
    structure = NO_FEEDBACK.with_changes(name="linear-test", n_local_models=1)
    return LmnCellModel(structure, refine_iterations=0).fit(synthetic_cell(3000.0, seed=2))


@pytest.fixture(scope="module")
def curved_model():
    return LmnCellModel(NO_FEEDBACK, refine_iterations=0).fit(curved_cell(0, 4000.0))


def _rest(n: int, voltage_V: np.ndarray | float) -> pd.DataFrame:
    return pd.DataFrame({
        "time_s": np.arange(n) * DT, "current_A": 0.0,
        "voltage_V": np.broadcast_to(voltage_V, (n,)).astype(float), "temperature_degC": 25.0,
    })  # fmt: skip


def _scalar_filter(y, y_hat, soc0, c, q, r, steady, warmup):
    """The scalar filter by hand: ``P⁻ = P + q``; start-up gain ``P⁻ c / (c² P⁻ + R)`` until
    ``P⁻ ≤ RATIO · steady``, then ``K = P_ss c / (c² P_ss + R)`` from the closed-form DARE;
    Joseph update. Returns the SoC after every sample and the sample of the hand-over."""
    p_ss = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r / c**2))
    k_ss = p_ss * c / (c * c * p_ss + r)
    s, p, handover, out = soc0, SD0**2, None, []
    for k in range(y.size):
        p += q
        if k >= warmup:
            if handover is None and p <= RATIO * steady:
                handover = k
            gain = k_ss if handover is not None else p * c / (c * c * p + r)
            s += gain * (y[k] - y_hat[k])
            p = (1.0 - gain * c) ** 2 * p + r * gain * gain
        out.append(s)
    return np.array(out), handover, k_ss


@pytest.mark.slow
def test_start_up_gain_hands_over_to_the_converged_kalman_gain(linear_model):
    net = linear_model.network_
    low, high = net.scalers[OUTPUT_COLUMN]
    observer = FuzzySocObserver(
        linear_model, ProcessNoise(soc=Q_SOC), R_NORM, initial_soc_sd=SD0, handover_ratio=RATIO
    )
    d = observer.design
    c = float(d.C[0, 0])
    # a slow voltage ramp at rest keeps an innovation the filter has to follow
    table = _rest(3000, low + 0.55 * (high - low) + 1e-5 * np.arange(3000))
    steps, handed = [], []
    observer.reset(0.2)
    dt = np.r_[0.0, np.full(len(table) - 1, DT)]
    for k, row in enumerate(table.itertuples()):
        steps.append(observer.step(row.current_A, row.voltage_V, 25.0, dt[k]))
        handed.append(observer.handed_over)
    y = (table["voltage_V"].to_numpy() - low) / (high - low)
    y_hat = (np.array([e.voltage_hat_V for e in steps]) - low) / (high - low)
    soc = np.array([e.soc_internal for e in steps])
    expected, handover, k_ss = _scalar_filter(
        y, y_hat, 0.2, c, Q_SOC, R_NORM, float(d.P[0, 0, 0]), net.max_lag
    )
    assert handover is not None and 0 < handover < 2000  # the case hands over
    assert k_ss == pytest.approx(float(d.K[0, 0]), rel=1e-9)  # the design's gain is the DARE's
    assert handed.index(True) == handover
    np.testing.assert_allclose(soc, expected, rtol=0.0, atol=1e-10)
    # at rest the a-priori output moves with the SoC only: ŷ(k) - ŷ(k-1) = c (ŝ(k-1) - ŝ(k-2))
    np.testing.assert_allclose(np.diff(y_hat[3:]), c * np.diff(soc[2:-1]), atol=1e-10)


@pytest.mark.slow
def test_blended_and_mean_gains_agree_until_the_hand_over_and_differ_after(curved_model):
    table = curved_cell(1, 1500.0)
    table["voltage_V"] += 0.02  # a model error the gains keep correcting
    runs, handovers, gains = {}, {}, {}
    for blending in ("validity", "mean"):
        observer = FuzzySocObserver(
            curved_model, ProcessNoise(soc=1e-8, slope_exponent=2.0), 1e-4, gain_blending=blending
        )
        gains[blending] = observer.design.K[:, 0]
        runs[blending] = estimate_by_steps(observer, table, 0.5).soc_internal
        handovers[blending] = observer.handed_over
    assert gains["validity"].max() / gains["validity"].min() > 1.3  # they follow the slope
    assert handovers == {"validity": True, "mean": True}
    diff = np.abs(runs["validity"] - runs["mean"])
    first = int(np.argmax(diff > 0.0))
    assert 0 < first < len(table) - 1000
    assert diff.max() > 1e-4  # ≫ rounding: the local gains act


@pytest.mark.slow
@pytest.mark.parametrize(("soc0", "margin"), [(1.0, 0.02), (0.5, 0.02), (0.9, 0.0)])
def test_the_soc_state_stays_in_its_box_on_a_long_rest_at_full_charge(curved_model, soc0, margin):
    """Two hours at rest with the voltage above the training range (and the model's rest
    voltage at full charge), still plausible: unbounded, the SoC state climbs above 100 %."""
    low, high = curved_model.network_.scalers[OUTPUT_COLUMN]
    table = _rest(72000, high + 0.1 * (high - low))
    observer = FuzzySocObserver(curved_model, ProcessNoise(soc=1e-8), 1e-4, soc_margin=margin)
    est = observer.estimate(table, soc_init=soc0)
    warm = curved_model.network_.max_lag
    assert np.isfinite(est.soc_sd).all() and np.all(est.soc_sd > 0.0)
    assert est.soc_internal[warm:].max() <= 1.0 + margin
    assert est.soc_internal[-1] == pytest.approx(1.0 + margin)  # the bound is what holds it
    unbounded = FuzzySocObserver(curved_model, ProcessNoise(soc=1e-8), 1e-4, soc_margin=1.0)
    assert unbounded.estimate(table, soc_init=soc0).soc_internal[-1] > 1.0 + margin


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["offset", "gain", "stuck", "jumps"])
def test_sensor_faults_never_give_nan_and_keep_the_box(curved_model, fault):
    table = curved_cell(3, 1500.0)
    full_scale = float(np.abs(table["current_A"]).max())
    if fault == "offset":
        table["current_A"] += 0.01 * full_scale
    elif fault == "gain":
        table["current_A"] *= 1.01
    elif fault == "stuck":
        table.loc[2000:2300, "voltage_V"] = float(table["voltage_V"].iloc[2000])
    else:  # voltage jumps to the edge of the plausible range and back
        table.loc[3000:3010, "voltage_V"] = 0.0
        table.loc[4000:4010, "voltage_V"] = 10.0
    for soc0 in (0.0, 0.5, 1.0):
        est = FuzzySocObserver(curved_model, ProcessNoise(soc=1e-9)).estimate(table, soc0)
        for field in (est.soc, est.soc_internal, est.voltage_hat_V, est.soc_sd):
            assert np.isfinite(field).all()
        assert np.all((est.soc_internal >= -0.02) & (est.soc_internal <= 1.02))


@pytest.mark.slow
def test_bad_hand_over_and_margin_options_are_refused_by_name(curved_model):
    with pytest.raises(ValueError, match="handover_ratio"):
        FuzzySocObserver(curved_model, handover_ratio=0.5)
    with pytest.raises(ValueError, match="soc_margin"):
        FuzzySocObserver(curved_model, soc_margin=-0.01)


@pytest.mark.slow
def test_the_iterated_start_up_update_inverts_the_curved_ocv_in_one_sample(curved_model):
    """At rest with an almost exact measurement (small R, a wide prior) the first correction
    should solve ``h(ŝ) = y``: the iterated update does (the next a-priori voltage is the
    measured one), the plain linearised update at the wrong guess stops short."""
    table = _rest(50, 0.0)
    table["soc"] = 0.8
    v_true = float(curved_model.simulate(table)[-1])
    table["voltage_V"] = v_true
    table = table.drop(columns="soc")
    warm = curved_model.network_.max_lag
    estimates = {}
    for iterations in (1, 20):
        observer = FuzzySocObserver(
            curved_model, ProcessNoise(soc=1e-9), 1e-6, initial_soc_sd=1.0,
            startup_iterations=iterations,
        )  # fmt: skip
        estimates[iterations] = observer.estimate(table, soc_init=0.1)
    iterated, plain = estimates[20], estimates[1]
    assert iterated.voltage_hat_V[warm + 1] == pytest.approx(v_true, abs=1e-3)
    assert iterated.soc_internal[warm] == pytest.approx(0.8, abs=0.01)
    assert abs(plain.soc_internal[warm] - 0.8) > 0.05
    with pytest.raises(ValueError, match="startup_iterations"):
        FuzzySocObserver(curved_model, startup_iterations=0)
