"""Varied repetitions: seeded, schema-valid, durations and load energy within the stated bounds."""

import numpy as np
import pandas as pd
import pytest

from nrmm.cycles import reference_cycle
from nrmm.cycles.repetitions import (
    RepetitionVariation,
    repetition_energy_bounds_J,
    vary_repetitions,
)
from nrmm.cycles.schema import validate_duty_cycle

DT = 0.01
QUIET = {"noise_W": 0.0, "pause_probability": 0.0}


@pytest.fixture(scope="module")
def cycle():
    return reference_cycle(1)


def _per_repetition(table):
    groups = table.groupby("cycle_index")
    return groups["load_power_W"].sum().to_numpy() * DT, groups.size().to_numpy() * DT


def test_same_seed_same_table_other_seed_other_table(cycle):
    a = vary_repetitions(cycle, 4, seed=5)
    pd.testing.assert_frame_equal(a, vary_repetitions(cycle, 4, seed=5))
    b = vary_repetitions(cycle, 4, seed=6)
    assert len(a) != len(b) or not np.array_equal(a["load_power_W"], b["load_power_W"])


def test_table_is_a_valid_duty_cycle_with_its_repetitions_labelled(cycle):
    table = vary_repetitions(cycle, 5, seed=1)
    checked = validate_duty_cycle(table)  # the 0.01 s grid, columns, units
    assert list(checked.columns) == [*cycle.columns, "cycle_index"]
    index = table["cycle_index"].to_numpy()
    assert index[0] == 0 and index[-1] == 4 and np.all(np.diff(index) >= 0)
    assert set(np.unique(index)) == set(range(5))
    assert table["accelerator"].between(0.0, 1.0).all()


def test_no_variation_gives_the_identical_repetitions_of_today(cycle):
    none = RepetitionVariation(duration_spread=0.0, phase_spread=0.0, amplitude_spread=0.0, **QUIET)
    table = vary_repetitions(cycle, 3, seed=2, variation=none)
    np.testing.assert_allclose(
        table["load_power_W"], np.tile(cycle["load_power_W"], 3), rtol=1e-12, atol=1e-9
    )


def test_durations_within_the_spread_and_pauses_within_their_range(cycle):
    v = RepetitionVariation(pause_probability=0.5)
    _, durations = _per_repetition(vary_repetitions(cycle, 60, seed=3, variation=v))
    base = len(cycle) * DT
    assert durations.min() >= 0.9 * base - DT
    assert durations.max() <= 1.1 * base + v.pause_max_s + DT
    quiet_table = vary_repetitions(cycle, 60, seed=3, variation=RepetitionVariation(**QUIET))
    _, quiet = _per_repetition(quiet_table)
    assert quiet.min() >= 0.9 * base - DT and quiet.max() <= 1.1 * base + DT
    assert quiet.max() - quiet.min() > 0.1 * base  # the spread is used, not just allowed


def test_load_energy_per_repetition_within_the_stated_bounds(cycle):
    v = RepetitionVariation(**QUIET)
    energy, _ = _per_repetition(vary_repetitions(cycle, 80, seed=4, variation=v))
    lo, hi = repetition_energy_bounds_J(cycle, v)
    assert np.all(energy >= lo) and np.all(energy <= hi)
    base = float(cycle["load_power_W"].sum()) * DT
    assert energy.min() < 0.92 * base and energy.max() > 1.08 * base  # it does vary


def test_a_uniform_stretch_scales_the_energy_with_the_length(cycle):
    """Phase and amplitude spreads 0: each repetition is the cycle slower or faster, so its
    load energy is the cycle's times its length ratio (an independent expectation)."""
    v = RepetitionVariation(phase_spread=0.0, amplitude_spread=0.0, **QUIET)
    energy, durations = _per_repetition(vary_repetitions(cycle, 20, seed=8, variation=v))
    base_e, base_t = float(cycle["load_power_W"].sum()) * DT, len(cycle) * DT
    np.testing.assert_allclose(energy / base_e, durations / base_t, rtol=5e-3)


def test_amplitude_alone_scales_the_load_by_one_factor_per_repetition(cycle):
    v = RepetitionVariation(duration_spread=0.0, phase_spread=0.0, **QUIET)
    table = vary_repetitions(cycle, 30, seed=9, variation=v)
    base = cycle["load_power_W"].to_numpy()
    busy = np.abs(base) > 1e3
    for _, rep in table.groupby("cycle_index"):
        ratio = rep["load_power_W"].to_numpy()[busy] / base[busy]
        assert np.ptp(ratio) < 1e-9 and 0.85 <= ratio[0] <= 1.15


def test_noise_has_the_stated_deviation(cycle):
    quiet = vary_repetitions(cycle, 20, seed=10, variation=RepetitionVariation(**QUIET))
    noisy = vary_repetitions(
        cycle, 20, seed=10, variation=RepetitionVariation(pause_probability=0.0)
    )
    noise = noisy["load_power_W"] - quiet["load_power_W"]
    assert noise.std() == pytest.approx(3000.0, rel=0.1)
    assert abs(noise.mean()) < 300.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"duration_spread": 1.0}, "variation.duration_spread"),
        ({"amplitude_spread": -0.1}, "variation.amplitude_spread"),
        ({"segments": 0}, "variation.segments"),
        ({"pause_probability": 1.5}, "variation.pause_probability"),
        ({"pause_min_s": 5.0, "pause_max_s": 2.0}, "pause_min_s <= pause_max_s"),
        ({"noise_W": float("nan")}, "variation.noise_W"),
    ],
)
def test_bad_variation_is_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RepetitionVariation(**kwargs)


def test_bad_repetitions_are_refused(cycle):
    with pytest.raises(ValueError, match="repetitions"):
        vary_repetitions(cycle, 0, seed=1)
