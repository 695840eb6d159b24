"""The fault plan: seeded schedules with the stated statistics, and its TOML table."""

import math

import numpy as np
import pytest

from nrmm.simulation.faults import (
    FAULT_KINDS,
    FaultEpisodes,
    FaultPlan,
    default_fault_plan,
    load_fault_plan,
)


def _starts(on):
    return int(np.count_nonzero(np.diff(on.astype(int), prepend=0) == 1))


def test_same_plan_same_schedule_and_another_seed_another():
    plan = default_fault_plan(seed=4)
    a, b = plan.schedule(100_000, 0.01), plan.schedule(100_000, 0.01)
    for kind in FAULT_KINDS:
        np.testing.assert_array_equal(a.active[kind], b.active[kind])
    other = default_fault_plan(seed=5).schedule(100_000, 0.01)
    assert any(not np.array_equal(a.active[k], other.active[k]) for k in FAULT_KINDS)


def test_episode_count_and_length_follow_the_plan():
    # 2000 episodes per hour of 0.1 s over 1 h: Poisson(2000) starts, each 10 steps long. With
    # uniform starts (rate lam per step) a step is active with probability 1 - exp(-lam L),
    # and an episode begins a new stretch (not overlapping the one before) with exp(-lam L).
    plan = FaultPlan(seed=1, qp_failure=FaultEpisodes(2000.0, 0.1))
    n, length, episodes = 360_000, 10, 2000
    schedule = plan.schedule(n, 0.01)
    on = schedule.active["qp_failure"]
    overlap_free = math.exp(-episodes / n * length)
    assert abs(_starts(on) - episodes * overlap_free) < 4 * math.sqrt(episodes)
    expected_active = n * (1.0 - overlap_free)
    assert abs(np.count_nonzero(on) - expected_active) < 4 * length * math.sqrt(episodes)
    for kind in FAULT_KINDS:
        if kind != "qp_failure":
            assert not schedule.active[kind].any()


def test_observation_faults_pick_a_listed_signal_and_a_non_finite_value():
    plan = FaultPlan(seed=2, observation_nonfinite=FaultEpisodes(3600.0, 0.05), signals=("soc",))
    s = plan.schedule(100_000, 0.01)
    on = s.active["observation_nonfinite"]
    assert on.any()
    assert set(np.unique(s.signal["observation_nonfinite"][on])) == {0}
    assert not np.isfinite(s.bad_value[on]).any()
    assert np.isnan(s.bad_value[~on]).all()


def test_toml_table_round_trip(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text(
        "[faults]\nseed = 7\nqp_failure = { rate_per_h = 120, duration_s = 0.1 }\n"
        'signals = ["speed_rad_s"]\nplant_limit_factor = 0.25\n[faults.sensors]\ncurrent = 1\n'
    )
    plan = load_fault_plan(path)
    assert plan.seed == 7 and plan.qp_failure == FaultEpisodes(120.0, 0.1)
    assert plan.signals == ("speed_rad_s",) and plan.plant_limit_factor == 0.25
    assert plan.sensors == {"current": 1}  # kept for the sensor models, not interpreted
    assert FaultPlan.from_mapping(plan.to_mapping()) == plan


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[faults]\nqp_failur = { rate_per_h = 1 }\n", "unknown key.*qp_failur"),
        ("[faults]\nqp_failure = { rate_per_h = -1 }\n", "qp_failure.*rate_per_h.*>= 0"),
        ("[faults]\nqp_failure = { rate_per_h = 'lots' }\n", "qp_failure.*expected a number"),
        ("[faults]\nsignals = ['voltage']\n", "signals"),
        ("[faults]\nseed = 1.5\n", "seed"),
        ("[other]\nx = 1\n", "no \\[faults\\] table"),
        ("[faults\n", "not valid TOML"),
    ],
)
def test_bad_plans_are_refused_naming_file_and_key(tmp_path, text, message):
    path = tmp_path / "plan.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        load_fault_plan(path)
    assert str(path) in str(info.value)
