"""The fuzzy observer on a network with the OCV curve in Q in place of the SoC.

The cell: ``v = OCV(s) + 0.15 s² + R(s) i`` with a knee near empty, ``R(s) = 0.015 + 0.02 s``;
the model is given the curve ``OCV`` only (sampled at irregular points), so its three local
models differ in the curve's coefficient and in the resistance, and the validities matter.
References: the model's own free run (``simulate``) and coulomb count, the true SoC of the
generated records, the curve's slope by a finite difference of ``np.interp``, the scalar DARE in
closed form, a scalar extended Kalman filter by hand, the batch run against the step-by-step
protocol run; and the Panasonic preset's structure on a record of its curve.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.estimation.base import (
    FLAG_CURRENT_MISSING,
    FLAG_TIME_IRREGULAR,
    FLAG_VOLTAGE_IMPLAUSIBLE,
    estimate_by_steps,
)
from nrmm.battery.estimation.fuzzy import (
    FuzzySocObserver,
    ProcessNoise,
    design_observer,
    measurement_noise_from_volts,
)
from nrmm.battery.estimation.fuzzy_design import local_slopes, ocv_slopes
from nrmm.battery.estimation.fuzzy_kernel import ocv_value_slope
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import (
    OCV_COLUMN,
    SOC_COLUMN,
    coulomb_count,
    lowpass_current,
    ocv_curve_value,
)
from nrmm.battery.models.lmn import OUTPUT_COLUMN, InputTerm, LocalModelNetwork
from nrmm.battery.models.structures import PANASONIC_18650PF, LmnStructure, PartitionTerm

from .test_fuzzy_stream import _damaged

CAP, DT = 2.0, 0.1
SOC_POINTS = np.linspace(0.0, 1.0, 173)  # no point at the local models' round SoC centres


def _ocv(soc):
    """The curve the model is given: 3.3 + 0.9 s - 0.5 e^{-s/0.04} (a knee at empty)."""
    return 3.3 + 0.9 * soc - 0.5 * np.exp(-np.asarray(soc) / 0.04)


CURVE = (tuple(SOC_POINTS), tuple(_ocv(SOC_POINTS)))
STRUCTURE = LmnStructure(
    "ocv-observer-test",
    inputs=(InputTerm(OCV_COLUMN, 0), InputTerm("current_A", 0)),
    partitions=(PartitionTerm(SOC_COLUMN, 0.6),),
    output_order=0,
    n_local_models=3,
    ocv_curve=CURVE,
)


def _cell(seed: int, soc_start: float, soc_end: float, n: int) -> pd.DataFrame:
    """Pulses of 5 s, mostly discharging, scaled to go from ``soc_start`` to ``soc_end``."""
    rng = np.random.default_rng(seed)
    i = np.repeat(rng.uniform(-6.0, 2.0, n // 50 + 1), 50)[:n]
    i[0] = 0.0
    i *= (soc_start - soc_end) * 3600.0 * CAP / (DT * -i.sum())
    soc = coulomb_count(i, DT, CAP, soc_start, 1.0)
    v = _ocv(soc) + 0.15 * soc**2 + (0.015 + 0.02 * soc) * i
    table = pd.DataFrame(
        {"time_s": np.arange(n) * DT, "current_A": i, "voltage_V": v, "temperature_degC": 25.0}
    )
    table.attrs |= {"capacity_Ah": CAP, "soc_start": soc_start}
    return table, soc


@pytest.fixture(scope="module")
def model():
    table, _ = _cell(0, 0.6, 0.0, 30_000)
    return LmnCellModel(
        STRUCTURE, refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0
    ).fit(table)


@pytest.fixture(scope="module")
def check():
    return _cell(11, 0.5, 0.03, 20_000)  # a held-out signal


@pytest.mark.slow
def test_free_run_equals_simulate_and_the_soc_the_coulomb_count(model, check):
    table, _ = check
    b_ocv = model.network_.theta[:, 0]
    assert np.ptp(b_ocv) > 0.05 * np.abs(b_ocv).mean()  # local models that differ
    observer = FuzzySocObserver(model)
    assert observer.design.n_x == 1
    free = observer.estimate(table, soc_init=0.5, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, model.simulate(table), rtol=0.0, atol=1e-9)
    counted = model.features(table)[SOC_COLUMN].to_numpy()
    np.testing.assert_allclose(free.soc_internal, counted, rtol=0.0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(
    "inputs",
    [
        (InputTerm(SOC_COLUMN, 0), InputTerm(OCV_COLUMN, 0), InputTerm("current_A", 0)),
        (InputTerm(OCV_COLUMN, 1), InputTerm("current_A", 0, delay=1)),
    ],
    ids=["soc-and-curve", "curve-lags"],
)
def test_an_soc_term_next_to_the_curve_and_a_curve_with_lags_run_free_exactly_and_converge(
    inputs, check
):
    structure = STRUCTURE.with_changes(name="ocv-variant-test", inputs=inputs)
    variant = LmnCellModel(
        structure, refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0
    ).fit(_cell(0, 0.6, 0.0, 30_000)[0])
    table, _ = check
    observer = FuzzySocObserver(variant)
    assert observer.design.n_x == max(t.delay + t.order + 1 for t in inputs[:-1])
    free = observer.estimate(table, soc_init=0.5, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, variant.simulate(table), rtol=0.0, atol=1e-9)
    est = observer.estimate(table, soc_init=0.35)
    truth = check[1]
    assert np.max(np.abs(est.soc[-1000:] - truth[-1000:])) < 0.01


@pytest.mark.slow
def test_the_gains_are_designed_on_the_curves_slope_at_each_local_models_soc_centre(model):
    net = model.network_
    low, high = net.scalers[SOC_COLUMN]
    v_low, v_high = net.scalers[OCV_COLUMN]
    centres = low + (high - low) * 0.5 * (net.lower[:, 0] + net.upper[:, 0])
    h = 1e-6
    gap = np.abs(centres[:, None] - SOC_POINTS[None, :]).min(axis=1)
    assert np.all(gap > 10 * h)  # the finite difference stays on one segment
    slope = (np.interp(centres + h, *CURVE) - np.interp(centres, *CURVE)) / h / (v_high - v_low)
    expected = net.theta[:, 0] * slope
    q, r = 1e-8, 1e-4
    d = design_observer(model, ProcessNoise(soc=q), r)
    np.testing.assert_allclose(d.C[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(local_slopes(model), d.C[:, 0], rtol=1e-12)
    p = 0.5 * (q + np.sqrt(q * q + 4.0 * q * r / expected**2))  # the scalar DARE
    np.testing.assert_allclose(d.K[:, 0], p * expected / (expected**2 * p + r), rtol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("offset", [-0.15, 0.15])
def test_a_start_15_points_off_converges_to_within_1_point(model, check, offset):
    table, truth = check
    est = FuzzySocObserver(model).estimate(table, soc_init=truth[0] + offset)
    assert abs(est.soc[0] - truth[0]) > 0.1
    assert np.max(np.abs(est.soc[-1000:] - truth[-1000:])) < 0.01


@pytest.mark.slow
def test_a_record_that_starts_near_empty_converges_from_a_guess_of_30_percent(model):
    table, truth = _cell(12, 0.08, 0.02, 12_000)
    est = FuzzySocObserver(model).estimate(table, soc_init=0.3)
    assert abs(est.soc[0] - truth[0]) > 0.15
    assert np.max(np.abs(est.soc[-1000:] - truth[-1000:])) < 0.01


@pytest.mark.slow
def test_near_empty_the_iterated_start_up_update_inverts_the_knee_in_one_sample(model):
    """From 30 % at a true 8 %, with a tight R the first correction should solve ``h(ŝ) = y``
    on the steep knee: the iterated update (relinearised on the curve) does, the plain
    update linearised at the guess stops short."""
    table, truth = _cell(12, 0.08, 0.02, 2_000)
    first = {}
    for iterations in (1, 10):
        observer = FuzzySocObserver(
            model, ProcessNoise(soc=1e-8), measurement_noise_from_volts(model, 0.005),
            startup_iterations=iterations,
        )  # fmt: skip
        first[iterations] = observer.estimate(table, soc_init=0.3).soc[0]
    assert abs(first[10] - truth[0]) < 0.003
    assert abs(first[1] - truth[0]) > 0.03


def _rest(n: int, voltage_V: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame({
        "time_s": np.arange(n) * DT, "current_A": 0.0, "voltage_V": voltage_V,
        "temperature_degC": 25.0,
    })  # fmt: skip


@pytest.mark.slow
def test_one_local_model_runs_the_extended_kalman_filter_of_the_curve_by_hand():
    """One local model at rest: ``ŷ = b g(s) + d``; the start-up gain ``P⁻ H / (H² P⁻ + R)``
    with ``H = b g'(s)`` at the estimate until ``P⁻ ≤ 2 P_ss``, then the DARE's gain for the
    slope at the SoC centre; the Joseph update with ``H`` at the estimate throughout."""
    train, _ = _cell(0, 0.6, 0.0, 30_000)
    one = LmnCellModel(
        STRUCTURE.with_changes(name="ocv-one-test", n_local_models=1), refine_iterations=0,
        regularization=0.0, coulombic_efficiency=1.0,
    ).fit(train)  # fmt: skip
    net = one.network_
    ((b, c_i, bias),) = net.theta
    i_low, i_high = net.scalers["current_A"]
    v_low, v_high = net.scalers[OCV_COLUMN]
    y_low, y_high = net.scalers[OUTPUT_COLUMN]
    d = c_i * (0.0 - i_low) / (i_high - i_low) + bias  # the rest's constant part

    def g(s):
        return (np.interp(s, *CURVE) - v_low) / (v_high - v_low)

    def slope(s, h=1e-7):
        return (g(s + h) - g(s)) / h

    n, q, r, sd0 = 3000, 1e-9, 1e-4, 0.3
    y = d + b * g(0.12) + 2e-5 * np.arange(n)  # a slow drift the filter has to follow
    observer = FuzzySocObserver(
        one, ProcessNoise(soc=q), r, initial_soc_sd=sd0, startup_iterations=1
    )
    est = estimate_by_steps(observer, _rest(n, y * (y_high - y_low) + y_low), soc_init=0.4)
    centre = net.scalers[SOC_COLUMN][0] + 0.5 * np.diff(net.scalers[SOC_COLUMN])[0]
    c_ss = b * slope(centre)
    p_ss = 0.5 * (q + np.sqrt(q * q + 4.0 * q * r / c_ss**2))
    k_ss = p_ss * c_ss / (c_ss**2 * p_ss + r)
    s, p, handover = 0.4, sd0**2, None
    soc, sd, y_hat = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        p += q
        y_hat[k], h = d + b * g(s), b * slope(s)
        if handover is None and p <= 2.0 * p_ss:
            handover = k
        gain = k_ss if handover is not None else p * h / (h * h * p + r)
        s += gain * (y[k] - y_hat[k])
        p = (1.0 - gain * h) ** 2 * p + r * gain * gain
        soc[k], sd[k] = s, np.sqrt(p)
    assert handover is not None and 10 < handover < n - 500
    np.testing.assert_allclose(est.voltage_hat_V, y_hat * (y_high - y_low) + y_low, atol=1e-9)
    # 1e-8: the slope by hand is a finite difference (the centre's slope online errs by 6e-3)
    np.testing.assert_allclose(est.soc_internal, soc, rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(est.soc_sd, sd, rtol=1e-5)


@pytest.mark.slow
def test_step_reproduces_estimate_sample_for_sample(model, check):
    table = _damaged(check[0])
    observer = FuzzySocObserver(model, ProcessNoise(soc=1e-8), 1e-4)
    batch = observer.estimate(table, soc_init=0.3)
    steps = estimate_by_steps(observer, table, soc_init=0.3)
    for field in ("soc", "soc_internal", "voltage_hat_V", "soc_sd"):
        np.testing.assert_array_equal(getattr(steps, field), getattr(batch, field), err_msg=field)
    np.testing.assert_array_equal(steps.flags, batch.flags)
    assert np.count_nonzero(batch.flags & FLAG_VOLTAGE_IMPLAUSIBLE) == 5
    assert np.count_nonzero(batch.flags & FLAG_CURRENT_MISSING) == 2
    assert np.count_nonzero(batch.flags & FLAG_TIME_IRREGULAR) == 2
    assert np.isfinite(batch.soc_internal).all() and observer.handed_over


@pytest.mark.slow
def test_the_panasonic_presets_structure_runs_free_exactly_and_converges():
    """The preset's Q (the shipped curve, currents with dead time 1, low passes, knee products)
    and Z (SoC, temperature) with M = 3, on a record of the curve, a resistance and a 30 s
    polarisation, warming from 20 to 30 degC."""

    def record(seed, soc_start, soc_end, n, cap=2.9):
        rng = np.random.default_rng(seed)
        i = np.repeat(rng.uniform(-8.0, 3.0, n // 50 + 1), 50)[:n]
        i[0] = 0.0
        i *= (soc_start - soc_end) * 3600.0 * cap / (DT * -i.sum())
        soc = coulomb_count(i, DT, cap, soc_start, 1.0)
        v = ocv_curve_value(soc, PANASONIC_18650PF.ocv_curve) + 0.03 * i
        table = pd.DataFrame({
            "time_s": np.arange(n) * DT, "current_A": i,
            "voltage_V": v + 0.02 * lowpass_current(i, DT, 30.0),
            "temperature_degC": np.linspace(20.0, 30.0, n),
        })  # fmt: skip
        table.attrs |= {"capacity_Ah": cap, "soc_start": soc_start}
        return table, soc

    preset = LmnCellModel(
        PANASONIC_18650PF.with_changes(n_local_models=3), refine_iterations=0,
        coulombic_efficiency=1.0,
    ).fit(record(0, 0.9, 0.05, 30_000)[0])  # fmt: skip
    table, truth = record(5, 0.8, 0.1, 20_000)
    observer = FuzzySocObserver(preset)
    free = observer.estimate(table, soc_init=0.8, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, preset.simulate(table), rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(free.soc_internal, truth, rtol=0.0, atol=1e-12)
    wrong = observer.estimate(table, soc_init=0.6)
    assert np.max(np.abs(wrong.soc[-1000:] - truth[-1000:])) < 0.01


def test_the_kernels_curve_is_np_interp_and_its_slope_the_segments_on_either_side():
    points = np.array([0.0, 0.1, 0.4, 1.0])
    values = np.array([3.0, 3.5, 3.6, 4.2])
    soc = np.array([-0.3, 0.0, 0.05, 0.1, 0.25, 0.4, 0.99, 1.0, 1.5])
    out = np.array([ocv_value_slope(s, points, values) for s in soc])
    np.testing.assert_allclose(out[:, 0], np.interp(soc, points, values), rtol=0.0, atol=1e-15)
    # the segment holding s, the right one at a breakpoint, the end segments beyond the ends
    expected = np.array([5.0, 5.0, 5.0, 1 / 3, 1 / 3, 1.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(out[:, 1], expected, rtol=1e-12)
    np.testing.assert_allclose(ocv_slopes(soc, points, values), expected, rtol=1e-12)


def _network(inputs, output_order):
    """A network of one local model with zero parameters: enough for the design's checks."""
    columns = {t.column for t in inputs} | {OUTPUT_COLUMN, SOC_COLUMN}
    n_parameters = output_order + sum(t.order + 1 for t in inputs) + 1
    return LocalModelNetwork(
        inputs=inputs, partition_columns=[SOC_COLUMN], k_sigma=[0.6], output_order=output_order,
        scalers={c: (0.0, 1.0) for c in columns}, lower=[[0.0]], upper=[[1.0]],
        theta=np.zeros((1, n_parameters)), dt_s=DT,
    )  # fmt: skip


def test_an_ocv_curve_with_output_feedback_and_a_network_without_the_soc_are_refused():
    ocv = (InputTerm(OCV_COLUMN, 0), InputTerm("current_A", 1))
    feedback = SimpleNamespace(network_=_network(ocv, 1), structure_=STRUCTURE)
    with pytest.raises(ValueError, match=r"without output feedback.*output_order 1"):
        design_observer(feedback)
    neither = SimpleNamespace(network_=_network((InputTerm("current_A", 1),), 0), structure_=None)
    with pytest.raises(ValueError, match=r"needs the SoC .* or an OCV curve .*\['current_A'\]"):
        design_observer(neither)
