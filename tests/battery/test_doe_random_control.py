"""The equal-budget random control of an optimal excitation: same pulses, rests and bounds,
charge-neutral sequences, a current spread within the bounds, and less information than the
design it controls."""

from __future__ import annotations

import numpy as np
import pytest

from nrmm.battery.doe.constraints import design_excitation, signal_log_det
from nrmm.battery.doe.random_control import random_control
from nrmm.lab.excitation import limitation_ratio
from tests.battery.test_doe import small_model

CYCLE = np.concatenate([np.full(40, -12.0), np.full(20, -4.0), np.full(20, 4.0), np.full(40, 12.0)])


def _design(charge_neutral: bool = True):
    return design_excitation(
        small_model(n_models=1, capacity_Ah=0.05), CYCLE, (0.3, 0.7), limitation_ratio,
        n_levels=2, sequence_s=4.0, max_iter=20, min_pulse_s=0.5, charge_neutral=charge_neutral,
    )  # fmt: skip


@pytest.mark.slow
def test_the_control_keeps_everything_but_the_optimised_current():
    design = _design()
    control = random_control(design, seed=3, hold_s=0.05)
    assert control.current_A.size == design.current_A.size  # the same budget
    np.testing.assert_array_equal(control.lower_A, design.lower_A)
    np.testing.assert_array_equal(control.upper_A, design.upper_A)
    optimal = np.zeros(design.current_A.size, bool)
    for seg in design.segments[design.segments.kind == "optimal"].itertuples():
        span = slice(seg.start, seg.start + seg.n_samples)
        optimal[span] = True
        assert abs(control.current_A[span].sum()) < 1e-8  # each sequence ends at its level
    np.testing.assert_array_equal(control.current_A[~optimal], design.current_A[~optimal])
    assert np.all(control.current_A >= design.lower_A - 1e-12)
    assert np.all(control.current_A <= design.upper_A + 1e-12)
    np.testing.assert_allclose(control.soc()[~optimal], design.soc()[~optimal], atol=1e-12)


@pytest.mark.slow
def test_the_control_spreads_within_the_bounds_and_holds_each_draw():
    design = _design()
    control = random_control(design, seed=4, hold_s=0.05)
    span = design.segments[design.segments.kind == "optimal"].iloc[0]
    u = control.current_A[span.start : span.start + span.n_samples]
    lo = design.lower_A[span.start : span.start + span.n_samples]
    hi = design.upper_A[span.start : span.start + span.n_samples]
    at_bound = np.isclose(u, lo) | np.isclose(u, hi)
    assert at_bound.mean() < 0.5  # a D-optimum sits at its bounds; a uniform draw does not
    fraction = (u - lo) / np.where(hi > lo, hi - lo, 1.0)
    assert np.ptp(fraction) > 0.3
    # the projection shifts all samples by one λ: within a hold of 5 samples the fraction is
    # constant wherever the bounds are
    held = fraction[: (fraction.size // 5) * 5].reshape(-1, 5)
    free = ~at_bound[: held.size].reshape(-1, 5).any(axis=1)
    assert np.allclose(held[free], held[free][:, :1])


@pytest.mark.slow
def test_the_optimal_design_carries_more_information_than_its_control():
    design = _design()
    model = small_model(n_models=1, capacity_Ah=0.05)
    seg = design.segments[design.segments.kind == "optimal"].iloc[0]
    span = slice(seg.start, seg.start + seg.n_samples)
    optimal = signal_log_det(model, design.current_A[span], seg.level)["log_det"]
    controls = [
        signal_log_det(model, random_control(design, seed=s).current_A[span], seg.level)["log_det"]
        for s in range(3)
    ]
    assert optimal > max(controls)


@pytest.mark.slow
def test_a_drifting_design_and_a_short_hold_are_refused():
    design = _design(charge_neutral=False)
    with pytest.raises(ValueError, match="charge-neutral design"):
        random_control(design)
    with pytest.raises(ValueError, match="hold_s"):
        random_control(_design(), hold_s=0.001)


@pytest.mark.slow
def test_cli_writes_the_random_control_beside_the_design(tmp_path, capsys):
    import json

    import pandas as pd

    from nrmm.battery.models.io import save_model
    from nrmm.cli.main import main

    ref = save_model(small_model(n_models=1, capacity_Ah=0.05), tmp_path / "ref.json")
    out, control = tmp_path / "excitation.parquet", tmp_path / "control.parquet"
    argv = [
        "battery", "doe", "--reference", str(ref), "--load-cycle", "lab-load-cycle",
        "--soc-range", "0.3", "0.7", "--out", str(out), "--sequence", "2", "--levels", "2",
        "--current-scale", "0.2", "--max-iter", "10", "--random-control", str(control), "--json",
    ]  # fmt: skip
    assert main(argv) == 2  # without --charge-neutral
    assert "--charge-neutral" in capsys.readouterr().err
    assert not out.exists() and not control.exists()
    assert main([*argv, "--charge-neutral"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["random_control"] == str(control)
    design, ctrl = pd.read_parquet(out), pd.read_parquet(control)
    assert len(ctrl) == len(design)
    np.testing.assert_array_equal(ctrl["lower_A"], design["lower_A"])
    assert np.all(ctrl["current_A"] >= ctrl["lower_A"] - 1e-12)
    assert np.all(ctrl["current_A"] <= ctrl["upper_A"] + 1e-12)
    assert not np.allclose(ctrl["current_A"], design["current_A"])
