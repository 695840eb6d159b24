"""Cycle detection by cross-correlation (eq. 4.79-4.80): periods known by construction."""

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from nrmm.control.forecast.base import LoadForecaster
from nrmm.control.forecast.cycle_detection import (
    CycleDetectionParameters,
    CycleDetector,
    detect_cycle,
    incremental_disturbance,
    normalised_cross_correlation,
    periodic_forecast,
    phase_lag,
    refined_period,
)
from nrmm.cycles import REFERENCE_CYCLES, reference_cycle

DT = 0.01
TSM = 0.25
PARAMS = CycleDetectionParameters()


def _shape(phase: np.ndarray, harmonics: int = 3, seed: int = 0) -> np.ndarray:
    """A random periodic load shape (W) of the cycle phase 0..1, with a square-wave part."""
    rng = np.random.default_rng(seed)
    out = 60e3 + 25e3 * np.sign(np.sin(2 * np.pi * (phase + rng.uniform())))
    for h in range(1, harmonics + 1):
        out += 40e3 / h * np.sin(2 * np.pi * h * phase + rng.uniform(0, 2 * np.pi))
    return out


def _periodic(period_s: float, duration_s: float, noise_W: float, seed: int) -> np.ndarray:
    t = np.arange(round(duration_s / DT)) * DT
    rng = np.random.default_rng(seed + 100)
    return _shape(t / period_s % 1.0, seed=seed) + noise_W * rng.standard_normal(t.size)


def _block_means(load: np.ndarray) -> np.ndarray:
    n = load.size // 25
    return load[: n * 25].reshape(n, 25).mean(axis=1)


def _run(detector: CycleDetector, load: np.ndarray, every: int = 0) -> list:
    """Feed a 10 ms signal; record (time, status) after every ``every``-th sample."""
    rows = []
    for k, value in enumerate(load):
        detector.update(k * DT, value)
        if every and (k + 1) % every == 0:
            rows.append(((k + 1) * DT, detector.status))
    return rows


def test_implements_the_load_forecaster_protocol():
    assert isinstance(CycleDetector(), LoadForecaster)


def test_ncc_is_one_at_lag_zero_and_at_an_exact_repetition_of_another_level():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(30)
    y = np.concatenate([3.0 * x + 7.0, rng.standard_normal(11), x])
    r = normalised_cross_correlation(y, x)
    assert r[0] == pytest.approx(1.0)
    assert r[41] == pytest.approx(1.0)  # 30 + 11 samples back, scaled and shifted copy
    assert np.all(np.abs(r) <= 1.0 + 1e-12)
    # against the definition, one lag by hand
    w = y[y.size - 30 - 5 : y.size - 5]
    assert r[5] == pytest.approx(np.corrcoef(x, w)[0, 1])


@pytest.mark.parametrize(("period_s", "seed"), [(37.5, 0), (61.0, 1), (23.25, 2)])
def test_noisy_periodic_signal_gives_its_period_within_one_sample(period_s, seed):
    load = _periodic(period_s, 3 * period_s + 90.0, noise_W=8e3, seed=seed)
    result = detect_cycle(_block_means(load), PARAMS)
    assert result.detected
    assert abs(result.s_cyc - period_s / TSM) <= 1.0


@pytest.mark.parametrize(("period_s", "seed"), [(54.15, 3), (37.6, 4), (23.12, 5)])
def test_a_period_between_master_samples_is_refined_to_a_fraction_of_one(period_s, seed):
    y = _block_means(_periodic(period_s, 3 * period_s + 10.0, noise_W=0.0, seed=seed))
    s_cyc = round(period_s / TSM)
    assert abs(refined_period(y, s_cyc, PARAMS) - period_s / TSM) < 0.1  # whole lags: ≤ 0.5
    result = detect_cycle(y, PARAMS)
    assert abs(result.period - period_s / TSM) < 0.1


def test_a_whole_period_is_not_moved_by_the_refinement():
    # a period of whole samples: R is symmetric about it, so the parabola's vertex stays put
    y = _block_means(_periodic(30.0, 100.0, noise_W=0.0, seed=9))
    assert refined_period(y, 120, PARAMS) == pytest.approx(120.0, abs=1e-9)


def test_the_forecast_of_a_period_between_samples_keeps_its_phase():
    # 54.15 s: a whole-sample period (54.25 s) would read the last cycle 0.1 s early per cycle
    period_s, now_s = 54.15, 180.0
    load = _periodic(period_s, now_s + 300.0, noise_W=0.0, seed=10)
    detector = CycleDetector()
    _run(detector, load[: round(now_s / DT)])
    assert abs(detector.status.t_cyc_s - period_s) < 0.02
    ends = np.arange(1, 800) * TSM
    truth = _block_means(load)[np.round((now_s + ends) / TSM).astype(int) - 1]
    refined = detector.forecast(ends - 0.5 * (TSM - DT)) - truth
    y = detector.y_cd
    whole = periodic_forecast(y, round(period_s / TSM), y.size - 1 + ends / TSM) - truth
    rms = [float(np.sqrt(np.mean(e**2))) for e in (refined, whole)]
    assert rms[0] < 0.25 * rms[1], rms


@pytest.mark.slow
def test_online_detector_finds_the_period_and_reports_it():
    detector = CycleDetector()
    _run(detector, _periodic(37.5, 250.0, noise_W=4e3, seed=3))
    status = detector.status
    assert status.detected and status.mode == "cycle"
    assert abs(status.t_cyc_s - 37.5) <= TSM
    assert 0.9 < status.confidence <= 1.0
    assert status.n_master_samples == 1000


@pytest.mark.slow
def test_period_change_is_detected_within_three_cycles():
    old, new = 40.0, 57.5
    change_s = 240.0
    load = np.concatenate(
        [
            _periodic(old, change_s, noise_W=4e3, seed=4),
            _periodic(new, 5 * new, noise_W=4e3, seed=5),
        ]
    )
    rows = _run(CycleDetector(), load, every=25)
    before = [s for t, s in rows if change_s - 40 < t <= change_s]
    assert all(abs(s.t_cyc_s - old) <= TSM for s in before)
    good = np.array([s.mode == "cycle" and abs(s.t_cyc_s - new) <= TSM for _, s in rows])
    times = np.array([t for t, _ in rows])
    settled = times[np.flatnonzero(~good)[-1] + 1]  # from here on the new period, and only it
    assert settled - change_s <= 3 * new
    assert settled - change_s >= 2 * new  # two repetitions are needed: not seen by chance


@pytest.mark.slow
def test_aperiodic_noise_is_not_detected_as_a_cycle():
    rng = np.random.default_rng(6)
    n = round(400.0 / DT)
    for tau_s in (0.5, 2.0):
        a = np.exp(-DT / tau_s)
        noise = 60e3 + lfilter([1 - a], [1, -a], rng.standard_normal(n)) * 3e5
        rows = _run(CycleDetector(), noise, every=25)
        assert not any(s.detected for _, s in rows)
        assert rows[-1][1].mode == "mean"


@pytest.mark.slow
def test_random_load_steps_are_rarely_taken_for_a_cycle():
    # piecewise-constant random "phases": levels U(-30, 180) kW, durations U(1, 10) s. A part
    # holding one or two steps matches every similar step; the spacing, whole-cycle and level
    # checks leave a small rate of coincidences (0.5 % of the time for this seed)
    rng = np.random.default_rng(6)
    n = round(600.0 / DT)
    durations = rng.uniform(1.0, 10.0, 400)
    levels = rng.uniform(-30e3, 180e3, 400)
    steps = np.repeat(levels, np.round(durations / DT).astype(int))[:n]
    rows = _run(CycleDetector(), steps + 4e3 * rng.standard_normal(n), every=25)
    assert np.mean([s.detected for _, s in rows]) < 0.02


@pytest.mark.slow
def test_forecast_of_a_periodic_signal_equals_the_true_future():
    period_s, now_s = 30.0, 200.0
    load = _periodic(period_s, now_s + 300.0, noise_W=0.0, seed=7)
    k_now = round(now_s / DT)  # samples 0 .. k_now - 1 are the past
    detector = CycleDetector()
    _run(detector, load[:k_now])
    assert detector.status.mode == "cycle"
    ends = np.concatenate([np.arange(1, 41), np.round(np.geomspace(44, 1000, 60))]) * TSM
    # a master sample is the mean of its block, stamped at the block's centre
    offsets = ends - 0.5 * (TSM - DT)
    truth = _block_means(load)[np.round((now_s + ends) / TSM).astype(int) - 1]
    np.testing.assert_allclose(detector.forecast(offsets), truth, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_incremental_disturbance_sums_back_to_the_trajectory():
    detector = CycleDetector()
    load = _periodic(25.0, 120.0, noise_W=2e3, seed=8)
    _run(detector, load)
    z_cd = detector.forecast(np.arange(1, 101) * TSM)
    dz = incremental_disturbance(z_cd, load[-1])
    assert dz[0] == pytest.approx(z_cd[0] - load[-1])  # eq. 4.80, i = 1
    np.testing.assert_allclose(load[-1] + np.cumsum(dz), z_cd, rtol=1e-12)


def test_periodic_forecast_repeats_the_last_cycle():
    y = np.arange(10.0)
    z = periodic_forecast(y, 4, np.array([9.0, 10.0, 13.0, 14.0, 17.0, 10.5]))
    np.testing.assert_allclose(z, [9.0, 6.0, 9.0, 6.0, 9.0, 6.5])


@pytest.mark.parametrize("number", sorted(REFERENCE_CYCLES))
def test_reference_cycles_back_to_back_give_their_durations(number):
    spec = REFERENCE_CYCLES[number]
    one = reference_cycle(number)["load_power_W"].to_numpy()
    repeats = int(np.ceil((2 * spec.duration_s + 170.0) / spec.duration_s)) + 1
    result = detect_cycle(_block_means(np.tile(one, repeats)), PARAMS)
    assert result.detected
    assert abs(result.s_cyc * TSM - spec.duration_s) <= TSM


def test_fallbacks_are_named_in_the_status():
    flat = np.full(round(30.0 / DT), 50e3)
    for fallback, expected in (("mean", 50e3), ("persistence", 50e3)):
        detector = CycleDetector(CycleDetectionParameters(fallback=fallback))
        assert detector.status.mode == "warm-up"
        _run(detector, flat)
        assert detector.status.mode == fallback and not detector.status.detected
        np.testing.assert_allclose(detector.forecast(np.array([0.0, 100.0])), expected)


def test_mean_fallback_is_the_mean_over_its_window():
    params = CycleDetectionParameters(fallback_window_s=20.0)
    detector = CycleDetector(params)
    _run(detector, np.concatenate([np.full(2500, 20e3), np.full(1500, 80e3)]))  # 25 s, 15 s
    assert detector.status.mode == "mean"
    expected = (5.0 * 20e3 + 15.0 * 80e3) / 20.0
    assert detector.forecast(np.array([1.0]))[0] == pytest.approx(expected)


@pytest.mark.slow
def test_lost_cycle_is_held_then_falls_back():
    period_s = 20.0
    load = np.concatenate(
        [
            _periodic(period_s, 160.0, 2e3, seed=9),
            40e3 + 2e3 * np.random.default_rng(9).standard_normal(round(60.0 / DT)),
        ]
    )
    rows = _run(CycleDetector(CycleDetectionParameters(hold_cycles=1.0)), load, every=25)
    modes = [s.mode for _, s in rows]
    assert "held" in modes
    held = [t for t, s in rows if s.mode == "held"]
    assert max(held) - min(held) <= period_s + TSM
    assert modes[-1] == "mean"


def test_invalid_input_is_rejected_or_counted():
    detector = CycleDetector()
    with pytest.raises(ValueError, match="update"):
        detector.forecast(np.array([1.0]))
    detector.update(0.0, 1.0)
    with pytest.raises(ValueError, match="dt_s"):
        detector.update(0.05, 1.0)
    detector.update(0.01, float("nan"))
    assert detector.status.n_invalid == 1
    with pytest.raises(ValueError, match="offsets_s"):
        detector.forecast(np.array([-1.0]))
    with pytest.raises(ValueError, match="history_s"):
        CycleDetectionParameters(history_s=50.0)
    with pytest.raises(ValueError, match="fallback"):
        CycleDetectionParameters(fallback="zero")
    with pytest.raises(ValueError, match="phase_window_s"):
        CycleDetectionParameters(phase_window_s=-1.0)


@pytest.mark.slow
def test_reset_forgets_the_history():
    detector = CycleDetector()
    _run(detector, _periodic(20.0, 100.0, 1e3, seed=10))
    assert detector.status.detected
    detector.reset()
    assert detector.status.n_master_samples == 0 and detector.status.mode == "warm-up"
    detector.update(5.0, 1.0)  # a new run may start at any time
    assert detector.y_cd.size == 0


def test_duty_cycle_table_interface():
    table = pd.DataFrame({"time_s": np.arange(3) * DT, "load_power_W": [1.0, 2.0, 3.0]})
    detector = CycleDetector()
    for t, p in zip(table["time_s"], table["load_power_W"], strict=True):
        detector.update(t, p)
    np.testing.assert_allclose(detector.forecast(np.array([0.5])), [3.0])  # warm-up: last value


def test_periodic_forecast_can_average_cycles():
    y = np.arange(10.0)  # cycles of 4 back from the end: [6..9], [2..5]
    z = periodic_forecast(y, 4, np.array([10.0, 9.0]), n_cycles=2)
    np.testing.assert_allclose(z, [(6.0 + 2.0) / 2, (9.0 + 5.0) / 2])
    z3 = periodic_forecast(y, 4, np.array([10.0]), n_cycles=3)  # only 2 whole cycles exist
    np.testing.assert_allclose(z3, [4.0])


@pytest.mark.slow
def test_anchored_forecast_starts_at_the_measured_load_and_decays_to_the_cycle():
    load = _periodic(20.0, 100.0, noise_W=3e3, seed=11)
    plain, anchored = CycleDetector(), CycleDetector(CycleDetectionParameters(anchor_tau_s=2.0))
    _run(plain, load)
    _run(anchored, load)
    offsets = np.array([0.0, 2.0, 60.0])
    z0, za = plain.forecast(offsets), anchored.forecast(offsets)
    assert za[0] == pytest.approx(load[-1])
    assert za[1] - z0[1] == pytest.approx((load[-1] - z0[0]) * np.exp(-1.0))
    assert za[2] == pytest.approx(z0[2], abs=1e-6 * abs(load[-1] - z0[0]) + 1e-9)


@pytest.mark.slow
def test_samples_since_change_counts_master_samples_from_the_detection():
    rows = _run(CycleDetector(), _periodic(30.0, 200.0, noise_W=2e3, seed=12), every=25)
    first = next(i for i, (_, s) in enumerate(rows) if s.mode == "cycle")
    assert rows[first][1].samples_since_change == 0
    last = rows[-1][1]
    assert last.mode == "cycle"
    assert last.samples_since_change == last.n_master_samples - rows[first][1].n_master_samples


@pytest.mark.slow
def test_samples_since_change_restarts_when_the_held_cycle_expires():
    load = np.concatenate(
        [
            _periodic(20.0, 160.0, 2e3, seed=9),
            40e3 + 2e3 * np.random.default_rng(9).standard_normal(round(60.0 / DT)),
        ]
    )
    rows = _run(CycleDetector(), load, every=25)
    expired = next(
        i
        for i in range(1, len(rows))
        if rows[i - 1][1].mode == "held" and rows[i][1].mode == "mean"
    )
    assert rows[expired][1].samples_since_change == 0
    assert rows[-1][1].samples_since_change == len(rows) - 1 - expired


def test_phase_lag_of_an_exact_repetition_is_its_period():
    y = _block_means(_periodic(54.15, 170.0, noise_W=0.0, seed=11))
    period = refined_period(y, round(54.15 / TSM), PARAMS)
    assert phase_lag(y, period, 32, 0.1) == pytest.approx(period)


def test_phase_lag_follows_a_repetition_that_paused():
    # a pause of 8 master samples inside the last cycle: now lies 128 samples after the same
    # phase of the cycle before, not 120
    y = _block_means(_periodic(30.0, 90.0, noise_W=0.0, seed=12))[: 2 * 120 + 100]
    paused = np.concatenate([y[: 2 * 120 + 20], np.full(8, y[2 * 120 + 20]), y[2 * 120 + 20 :]])
    assert phase_lag(paused, 120.0, 32, 0.1) == pytest.approx(128.0)
    assert phase_lag(paused, 120.0, 0, 0.1) == pytest.approx(120.0)  # no window: the period
    z = periodic_forecast(paused, 120.0, paused.size - 1 + np.arange(1.0, 20.0), lag=128.0)
    np.testing.assert_allclose(z, y[120 + 100 : 120 + 119], rtol=0, atol=1e-9)
