"""Cycle generators: their statistics match the requested targets; seeds reproduce."""

import numpy as np
import pandas as pd
import pytest

from nrmm.cycles import (
    CYCLE_TYPES,
    REFERENCE_CYCLES,
    Phase,
    generate_cycle,
    operating_session,
    reference_cycle,
    render_phases,
)
from nrmm.cycles.phases import RenderSettings
from nrmm.cycles.wheel_loader import cycle_phases, nominal_phases


@pytest.mark.parametrize("number", [1, 2, 3, 4])
def test_reference_cycles_match_table_5_2_duration_and_mean_load(number):
    spec = REFERENCE_CYCLES[number]
    table = reference_cycle(number)
    assert len(table) * 0.01 == pytest.approx(spec.duration_s, abs=1e-9)
    assert table["load_power_W"].mean() == pytest.approx(spec.mean_load_W, rel=1e-9)
    assert table["accelerator"].between(0, 1).all()
    assert (table["load_power_W"] < 0).any()  # regenerative braking phases
    assert (table["driving_speed_m_s"] < -0.5).any()  # reversing
    pd.testing.assert_frame_equal(table, reference_cycle(f"reference-{number}"))


def test_reference_cycle_rejects_unknown_numbers():
    with pytest.raises(ValueError, match="expected one of"):
        reference_cycle(5)
    with pytest.raises(ValueError, match="reference-1"):
        reference_cycle("cycle-x")


@pytest.mark.parametrize("kind", CYCLE_TYPES)
def test_generate_cycle_duration_seed_and_mean_load_target(kind):
    a = generate_cycle(kind, 123.45, seed=7)
    assert len(a) == 12345
    np.testing.assert_allclose(np.diff(a["time_s"]), 0.01, atol=1e-9)
    pd.testing.assert_frame_equal(a, generate_cycle(kind, 123.45, seed=7))
    assert not a.equals(generate_cycle(kind, 123.45, seed=8))
    b = generate_cycle(kind, 100.0, seed=1, mean_load_W=55e3)
    assert b["load_power_W"].mean() == pytest.approx(55e3, rel=1e-12)


@pytest.mark.slow
def test_phase_variability_matches_the_requested_spread():
    rng = np.random.default_rng(11)
    spread = 0.2
    nominal = nominal_phases("y")
    samples = np.array(
        [[p.duration_s for p in cycle_phases("y", rng, spread)] for _ in range(2000)]
    )
    d0 = np.array([p.duration_s for p in nominal])
    np.testing.assert_allclose(samples.mean(axis=0) / d0, 1.0, atol=0.01)
    # uniform within ± spread: std = spread d / sqrt(3)
    np.testing.assert_allclose(samples.std(axis=0) / d0, spread / np.sqrt(3), rtol=0.08)
    assert np.all(samples.min(axis=0) >= d0 * (1 - spread))
    assert np.all(samples.max(axis=0) <= d0 * (1 + spread))


def test_render_noise_and_peak_match_their_parameters():
    settings = RenderSettings(noise_W=5000.0, noise_tau_s=0.1)
    flat = render_phases([Phase("flat", 600.0, 50e3, 0.5, 1.0)], seed=3, settings=settings)
    assert flat["load_power_W"].std() == pytest.approx(5000.0, rel=0.08)
    assert flat["load_power_W"].mean() == pytest.approx(50e3, rel=0.01)
    quiet = RenderSettings(noise_W=0.0, load_tau_s=0.0)
    peak = render_phases(
        [Phase("peak", 10.0, 20e3, 0.9, 0.0, peak_W=100e3)], seed=0, settings=quiet
    )
    assert peak["load_power_W"].max() == pytest.approx(120e3, rel=1e-4)
    assert peak["load_power_W"].mean() == pytest.approx(
        20e3 + 0.5 * 100e3, rel=1e-3
    )  # mean sin² = ½


def test_bad_generator_input():
    with pytest.raises(ValueError, match="cycle_type"):
        generate_cycle("w", 10.0)
    with pytest.raises(ValueError, match="duration_s"):
        generate_cycle("y", 0.0)
    with pytest.raises(ValueError, match="accelerator"):
        Phase("x", 1.0, 0.0, 1.5, 0.0)
    with pytest.raises(ValueError, match="spread"):
        cycle_phases("y", np.random.default_rng(0), spread=1.0)


@pytest.mark.slow
def test_operating_session_structure():
    session = operating_session(3600.0, seed=5)
    assert len(session) == 360000
    pd.testing.assert_frame_equal(
        operating_session(200.0, seed=5), operating_session(200.0, seed=5)
    )
    work = session[session["cycle_index"] >= 0]
    types = work.groupby("cycle_index")["cycle_type"].agg(["first", "nunique"])
    assert (types["nunique"] == 1).all()
    # blocks: a type repeats 3..8 times, then the operation changes
    blocks = (types["first"] != types["first"].shift()).cumsum()
    lengths = types.groupby(blocks).size()
    assert lengths.iloc[:-1].between(3, 8).all()  # the last block may be cut by the duration
    firsts = types["first"].groupby(blocks).first().to_numpy()
    assert np.all(firsts[1:] != firsts[:-1])
    assert set(session["cycle_type"]) <= {*CYCLE_TYPES, "transfer"}
    assert (session.loc[session["cycle_type"] == "transfer", "cycle_index"] == -1).all()
