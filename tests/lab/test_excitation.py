import itertools

import numpy as np
import pytest

from nrmm.lab import (
    load_cycle,
    random_excitation,
    soc_validation,
    step_profile,
    temperature_validation,
)
from nrmm.lab.excitation import limitation_ratio


def _runs(current):
    """(level, length) of each constant run."""
    edges = np.flatnonzero(np.diff(current)) + 1
    bounds = np.concatenate([[0], edges, [current.size]])
    return [(current[a], (b - a)) for a, b in itertools.pairwise(bounds)]


def test_step_profile_walks_down_to_10_percent_and_back():
    signal = step_profile(seed=1)
    soc = signal.soc_trajectory(4.4)
    assert soc.min() == pytest.approx(0.1, abs=0.03)
    assert soc[-1] == pytest.approx(0.9, abs=0.03)
    runs = _runs(signal.current_A)
    rates = [abs(level) / 4.4 for level, _ in runs if level != 0]
    assert min(rates) >= 0.5 - 1e-9 and max(rates) <= 3.0 + 1e-9
    holds = [n * 0.01 for level, n in runs if level != 0]
    assert min(holds) >= 10.0 - 1e-6 and max(holds) <= 60.0 + 1e-6
    rests = [n * 0.01 for level, n in runs if level == 0]
    assert rests == pytest.approx([30.0] * len(rests))


def test_random_excitation_respects_bounds_and_limitation_ratio():
    signal = random_excitation(duration_s=1800.0, seed=3)
    soc = np.concatenate([[signal.initial_soc], signal.soc_trajectory(4.4)[:-1]])
    current = signal.current_A
    starts = np.concatenate([[0], np.flatnonzero(np.diff(current)) + 1])
    ratio_dis, ratio_ch = limitation_ratio(soc[starts], 0.05, 0.95)  # at the start of each level
    assert signal.duration_s == pytest.approx(1800.0)
    assert np.all(-current[starts] <= 20.0 * 4.4 * ratio_dis + 1e-6)
    assert np.all(current[starts] <= 10.0 * 4.4 * ratio_ch + 1e-6)
    assert current.min() < -60.0  # high dynamic: peaks well above 10C
    assert 0.05 < soc.min() and soc.max() < 0.95


def test_limitation_ratio_shape():
    dis, ch = limitation_ratio(np.array([0.0, 0.5, 1.0]))
    assert dis == pytest.approx([0.1, 1.0, 1.0]) and ch == pytest.approx([1.0, 1.0, 0.1])


def test_load_cycle_has_zero_mean_and_20C_peaks():
    cycle = load_cycle()
    assert cycle.duration_s == pytest.approx(42.0, abs=0.5)
    assert cycle.current_A.mean() == pytest.approx(0.0, abs=1e-9)
    assert cycle.current_A.min() == pytest.approx(-20.0 * 4.4)
    assert cycle.current_A.max() < 15.0 * 4.4


def test_soc_validation_passes_every_target():
    targets = (0.85, 0.6, 0.7, 0.5)
    signal = soc_validation(soc_targets=targets, seed=2)
    soc = signal.soc_trajectory(4.4)
    assert soc.min() <= 0.5 and soc.max() <= 0.86
    # the mean changes direction at each target: a dip below 0.6 happens before the rise past 0.7
    first_below = np.argmax(soc <= 0.6)
    assert np.any(soc[first_below:] >= 0.7)
    assert signal.current_A.min() < -10.0 * 4.4


def test_temperature_validation_runs_the_chamber_programme_per_soc_level():
    signal = temperature_validation(soc_levels=(0.8, 0.5), ramp_K_per_min=7.0, seed=1)
    ambient = signal.ambient_degC
    assert ambient.max() == pytest.approx(32.0, abs=0.01)
    assert ambient.min() == pytest.approx(18.0, abs=0.01)
    soc = signal.soc_trajectory(4.4)
    level_two = soc[-ambient.size // 3 :]  # the last programme runs at the second level
    assert np.median(level_two) == pytest.approx(0.5, abs=0.03)


def test_signals_are_seeded():
    a, b, c = step_profile(seed=1), step_profile(seed=1), step_profile(seed=2)
    assert np.array_equal(a.current_A, b.current_A)
    assert not np.array_equal(a.current_A, c.current_A)


def test_bad_signal_parameters_are_refused():
    with pytest.raises(ValueError, match="soc_low < soc_high"):
        step_profile(soc_low=0.9, soc_high=0.1)
    with pytest.raises(ValueError, match="capacity_Ah"):
        load_cycle(capacity_Ah=0.0)
    with pytest.raises(ValueError, match="soc_targets"):
        soc_validation(soc_targets=(0.5,))
