"""Optimal DoE: gradient vs finite differences, FIM closed form, bounds, optimiser gain,
extensions (8:1 rests, SoC levels), CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nrmm.battery.doe.constraints import (
    design_excitation,
    histogram_bounds,
    limit_bounds,
    load_histogram,
    signal_log_det,
)
from nrmm.battery.doe.fisher import (
    criteria,
    fisher_information,
    log_det_and_gradient,
    sensitivities,
)
from nrmm.battery.doe.optimizer import DOptimalDesign, project_charge_neutral
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.io import save_model
from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.structures import GAMMA1, GAMMA5
from nrmm.lab import load_cycle
from nrmm.lab.excitation import limitation_ratio

SCALERS = {
    "voltage_V": (2.5, 3.6),
    "current_A": (-20.0, 20.0),
    "soc_counted": (0.0, 1.0),
    "hyst": (-1.0, 1.0),
    "relax_A": (-5.0, 5.0),
}


def small_model(relax: bool = False, n_models: int = 3, capacity_Ah: float = 0.0046):
    """A hand-made LMN: n = 2, current order 2 (+ relax order 1), Z = [SoC, hyst]."""
    rng = np.random.default_rng(1)
    inputs = [InputTerm("current_A", 2)] + ([InputTerm("relax_A", 1)] if relax else [])
    p = 2 + sum(t.order + 1 for t in inputs) + 1
    theta = rng.normal(0.0, 0.1, (n_models, p))
    theta[:, 0], theta[:, 1] = 0.6, 0.2
    lower = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])[:n_models]
    upper = np.array([[0.3, 1.0], [0.6, 1.0], [1.0, 1.0]])[:n_models]
    if n_models == 1:
        upper = np.array([[1.0, 1.0]])
    net = LocalModelNetwork(
        inputs, ["soc_counted", "hyst"], [0.5, 0.05], 2, SCALERS, lower, upper, theta, 0.01
    )
    return LmnCellModel.from_parts(
        net, GAMMA5 if relax else GAMMA1, capacity_Ah, 0.2 if relax else None, 0.99
    )


def _design(n: int = 200, seed: int = 0) -> np.ndarray:
    u = 5.0 + np.random.default_rng(seed).uniform(-10.0, 10.0, n)
    u[np.abs(u) < 1.0] = 3.0  # away from the hysteresis threshold and η's switch at 0
    return u


@pytest.mark.slow
@pytest.mark.parametrize("relax", [False, True])
def test_gradient_matches_central_differences(relax):
    model = small_model(relax=relax)
    u = _design()
    _, grad = log_det_and_gradient(model, u, 0.2)
    h = 1e-4
    samples = np.arange(0, u.size, 3)  # every third sample: the whole record, a third the cost
    fd = np.empty(samples.size)
    for n, r in enumerate(samples):
        d = np.zeros(u.size)
        d[r] = h
        plus = log_det_and_gradient(model, u + d, 0.2, gradient=False)[0]
        minus = log_det_and_gradient(model, u - d, 0.2, gradient=False)[0]
        fd[n] = (plus - minus) / (2 * h)
    assert np.max(np.abs(grad[samples] - fd)) / np.max(np.abs(fd)) < 1e-5


def test_gradient_matches_sensitivity_differences_when_ill_conditioned():
    # SoC barely moves: Ψ's blocks nearly proportional (cond ~1e10), J's differences are noise;
    # compare the adjoint with tr(I⁻¹ dI) from differenced Ψ instead (eq. 2.17)
    model = small_model(capacity_Ah=0.003)
    u = np.random.default_rng(0).uniform(-10.0, 10.0, 200)
    u[np.abs(u) < 1.0] = 3.0
    _, grad = log_det_and_gradient(model, u, 0.5)
    psi = sensitivities(model, u, 0.5).psi
    fim = psi.T @ psi
    for r in (1, 5, 50, 150):
        d = np.zeros(u.size)
        d[r] = 1e-5
        dpsi = (sensitivities(model, u + d, 0.5).psi - sensitivities(model, u - d, 0.5).psi) / 2e-5
        expected = np.trace(np.linalg.solve(fim, dpsi.T @ psi + psi.T @ dpsi))
        assert grad[r] == pytest.approx(expected, rel=1e-5)


def test_fim_of_a_linear_regression_design_matches_the_closed_form():
    # one local model with no output feedback: ŷ(k) = b0 u(k) + b1 u(k-1) + b2 u(k-2) + c
    model = small_model(n_models=1)
    model.network_.theta[:] = [[0.0, 0.0, 0.3, -0.2, 0.1, 0.05]]
    rng = np.random.default_rng(3)
    current = np.where(rng.uniform(size=400) < 0.5, -20.0, 20.0)  # u = 0 or 1 normalised
    y_init = 3.0
    sens = sensitivities(model, current, 0.5, y_init_V=y_init)
    u = (current + 20.0) / 40.0
    y0 = (y_init - 2.5) / 1.1
    y = np.full(u.size, y0)
    y[2:] = 0.3 * u[2:] - 0.2 * u[1:-1] + 0.1 * u[:-2] + 0.05
    k = np.arange(2, u.size)
    x = np.column_stack([y[k - 1], y[k - 2], u[k], u[k - 1], u[k - 2], np.ones(k.size)])
    sigma = 0.01
    assert np.allclose(fisher_information(sens.psi, sigma), x.T @ x / sigma**2, rtol=1e-12)
    fim = fisher_information(sens.psi, sigma)
    assert fim[-1, -1] == pytest.approx(k.size / sigma**2)  # Σ 1²
    assert fim[2, 2] == pytest.approx(np.sum(u[2:] ** 2) / sigma**2)  # Σ u(k)²
    crit = criteria(fim)
    eig = np.linalg.eigvalsh(x.T @ x / sigma**2)
    assert crit["log_det"] == pytest.approx(np.sum(np.log(eig)))
    assert crit["A"] == pytest.approx(np.sum(1 / eig))
    assert crit["E"] == pytest.approx(eig[0])


def test_histogram_bounds_follow_the_density():
    current = load_cycle().current_A
    edges, density = load_histogram(current, 6)
    lower, upper = histogram_bounds(current, 6000, 0.01, 6, max_piece_s=2.0)
    assert lower.shape == upper.shape == (6000,)
    for j in range(6):
        share = np.mean(np.isclose(lower, edges[j]) & np.isclose(upper, edges[j + 1]))
        assert share == pytest.approx(density[j], abs=1 / 6000)
    with pytest.raises(ValueError, match="n_intervals"):
        load_histogram(current, 0)


@pytest.mark.slow
def test_optimiser_stays_in_bounds_and_beats_step_and_random_signals():
    model = small_model()
    n = 300
    lower, upper = histogram_bounds(_design(2000, 1), n, 0.01, 4, max_piece_s=0.5)
    lower, upper = limit_bounds(lower, upper, 0.5, 15.0, 15.0, limitation_ratio)
    opt = DOptimalDesign(max_iter=300, seed=5).fit(model, lower, upper, soc_start=0.5)
    u = opt.current_A_
    assert np.all(u >= lower) and np.all(u <= upper)
    assert opt.log_det_ > opt.initial_log_det_
    assert all(b >= a for a, b in zip(opt.history_, opt.history_[1:], strict=False))
    rng = np.random.default_rng(11)
    for _ in range(20):
        random_value = log_det_and_gradient(model, rng.uniform(lower, upper), 0.5, gradient=False)[
            0
        ]
        assert opt.log_det_ > random_value
    # step profile within the same bounds: alternate the upper and lower bound every 0.5 s
    step = np.where((np.arange(n) // 50) % 2 == 0, upper, lower)
    assert opt.log_det_ > log_det_and_gradient(model, step, 0.5, gradient=False)[0]


@pytest.mark.slow
def test_charge_neutral_projection_and_design():
    rng = np.random.default_rng(2)
    lower, upper = rng.uniform(-20.0, -1.0, 500), rng.uniform(0.5, 10.0, 500)
    v = rng.normal(0.0, 30.0, 500)
    u = project_charge_neutral(v, lower, upper)
    assert abs(u.sum()) < 1e-8 and np.all(u >= lower) and np.all(u <= upper)
    # optimality of the projection: no feasible pair move brings it closer to v
    w = project_charge_neutral(v + 1e-3 * rng.normal(size=500), lower, upper)
    assert np.sum((u - v) ** 2) <= np.sum((w - v) ** 2) + 1e-9
    model = small_model()
    opt = DOptimalDesign(max_iter=50, charge_neutral=True).fit(model, lower[:300], upper[:300], 0.5)
    assert abs(opt.current_A_.sum()) < 1e-8
    assert opt.log_det_ > opt.initial_log_det_


@pytest.mark.slow
def test_extended_signal_keeps_rest_ratio_and_reaches_each_level():
    model = small_model(n_models=1, capacity_Ah=0.05)
    cycle = np.concatenate([np.full(50, -15.0), np.full(30, 10.0), np.full(20, 2.0)])
    design = design_excitation(
        model,
        cycle,
        (0.3, 0.7),
        limitation_ratio,
        n_levels=3,
        sequence_s=2.0,
        max_iter=20,
        min_pulse_s=0.5,
    )
    seg = design.segments
    soc = design.soc()
    pulses = seg[seg.kind == "pulse"].index
    assert len(pulses) == 4  # in front of each level and after the last
    for i in pulses:
        assert seg.kind[i + 1] == "rest"
        assert seg.n_samples[i + 1] == 8 * seg.n_samples[i]
        end = seg.start[i] + seg.n_samples[i] - 1
        assert soc[end] == pytest.approx(seg.soc_target[i], abs=1e-9)
    levels = seg[seg.kind == "optimal"]
    assert np.allclose(levels.level, [0.7 - 0.4 / 6, 0.5, 0.3 + 0.4 / 6])
    assert np.all(design.current_A >= design.lower_A - 1e-12)
    assert np.all(design.current_A <= design.upper_A + 1e-12)
    for row in levels.itertuples():
        assert soc[row.start - 1] == pytest.approx(row.level, abs=1e-9)
    assert all(level["limit_violation_A"] == 0.0 for level in design.levels)
    crit = signal_log_det(model, design.current_A, design.initial_soc)
    assert np.isfinite(crit["log_det"])


def test_bad_input_names_expected_and_got():
    model = small_model()
    with pytest.raises(ValueError, match="soc_range"):
        design_excitation(model, load_cycle().current_A, (0.8, 0.2), limitation_ratio)
    with pytest.raises(ValueError, match="bounds"):
        DOptimalDesign().fit(model, np.ones(50), np.zeros(50), 0.5)
    with pytest.raises(ValueError, match="current_A"):
        sensitivities(model, np.zeros(3), 0.5)


@pytest.mark.slow
def test_cli_writes_a_profile_the_lab_can_read(tmp_path, capsys):
    from nrmm.cli.lab_cmd import read_profile
    from nrmm.cli.main import main

    model = small_model(n_models=1, capacity_Ah=0.05)
    ref = save_model(model, tmp_path / "ref.json")
    out = tmp_path / "excitation.parquet"
    argv = [
        "battery", "doe", "--reference", str(ref), "--load-cycle", "lab-load-cycle",
        "--soc-range", "0.3", "0.7", "--out", str(out), "--sequence", "2", "--levels", "2",
        "--current-scale", "0.2", "--max-iter", "10", "--charge-neutral", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["ok"] and 0.3 <= payload["soc_min"] and payload["soc_max"] <= 0.7 + 1e-9
    signal = read_profile(str(out), payload["initial_soc"])
    assert signal.dt_s == pytest.approx(0.01)
    # without --initial-soc the lab starts the profile at its planned SoC (one 10 ms step on)
    assert read_profile(str(out)).initial_soc == pytest.approx(payload["initial_soc"], abs=1e-4)
    bad = [*argv[:5], "x.txt", *argv[6:]]
    assert main(bad) == 2
    assert "x.txt" in capsys.readouterr().err


def small_feedback_free_model() -> LmnCellModel:
    """A hand-made LMN without output feedback on [SoC, current, current low-passed at 0.05 s]."""
    from nrmm.battery.models.features import lowpass_column
    from nrmm.battery.models.structures import LmnStructure, PartitionTerm

    column = lowpass_column(0.05)
    inputs = (InputTerm("soc_counted", 0), InputTerm("current_A", 0), InputTerm(column, 0))
    structure = LmnStructure(
        "feedback-free-test",
        inputs=inputs,
        partitions=(PartitionTerm("soc_counted", 0.5), PartitionTerm("hyst", 0.05, (0.0,))),
        output_order=0,
        n_local_models=3,
        lowpass_time_constants_s=(0.05,),
    )
    theta = np.random.default_rng(2).normal(0.0, 0.3, (3, 4))
    lower = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])
    upper = np.array([[0.3, 1.0], [0.6, 1.0], [1.0, 1.0]])
    scalers = {**SCALERS, column: (-20.0, 20.0)}
    net = LocalModelNetwork(
        inputs, ["soc_counted", "hyst"], [0.5, 0.05], 0, scalers, lower, upper, theta, 0.01
    )
    return LmnCellModel.from_parts(net, structure, 0.0046, None, 0.99)


def _gradient_gap(model, u: np.ndarray, prior: float, h: float = 1e-4) -> float:
    """Largest gap of the adjoint gradient of log det to central differences at every seventh
    sample, relative to the largest difference quotient."""
    _, grad = log_det_and_gradient(model, u, 0.2, prior_information=prior)
    samples = np.arange(0, u.size, 7)
    fd = np.empty(samples.size)
    for n, r in enumerate(samples):
        d = np.zeros(u.size)
        d[r] = h
        plus = log_det_and_gradient(model, u + d, 0.2, gradient=False, prior_information=prior)[0]
        minus = log_det_and_gradient(model, u - d, 0.2, gradient=False, prior_information=prior)[0]
        fd[n] = (plus - minus) / (2 * h)
    return float(np.max(np.abs(grad[samples] - fd)) / np.max(np.abs(fd)))


@pytest.mark.slow
@pytest.mark.parametrize("prior", [0.0, 1e-2])
def test_gradient_of_a_feedback_free_model_matches_central_differences(prior):
    model = small_feedback_free_model()
    u = _design(seed=4)
    assert _gradient_gap(model, u, prior) < 1e-5


def test_a_weak_prior_makes_a_short_sequence_designable():
    # a big cell: the SoC hardly moves in 200 samples, so each local model's SoC term and bias
    # are inseparable and the plain FIM is singular; the prior I + I_prior is regular, and it
    # changes log det by no more than the prior's own share in the informed directions
    model = small_feedback_free_model()
    model.capacity_Ah_ = 50.0
    u = _design(seed=5)
    plain, _ = log_det_and_gradient(model, u, 0.5, gradient=False)
    assert plain == float("-inf")
    value, grad = log_det_and_gradient(model, u, 0.5, prior_information=1e-4)
    assert np.isfinite(value) and grad is not None and np.all(np.isfinite(grad))
    design = DOptimalDesign(max_iter=5, seed=1).fit(
        model, np.full(u.size, -10.0), np.full(u.size, 10.0), 0.5
    )
    assert design.log_det_ >= design.initial_log_det_
    with pytest.raises(ValueError, match="prior_information"):
        log_det_and_gradient(model, u, 0.5, prior_information=-1.0)


def small_curve_and_knee_model() -> LmnCellModel:
    """A hand-made LMN without output feedback on [OCV curve, current, κ, κ·i, κ·i_0.05s]
    (every SoC-dependent feature of the Panasonic preset)."""
    from nrmm.battery.models.features import KNEE_COLUMN, OCV_COLUMN, knee_column, lowpass_column
    from nrmm.battery.models.structures import LmnStructure, PartitionTerm

    low = lowpass_column(0.05)
    columns = (OCV_COLUMN, "current_A", KNEE_COLUMN, knee_column("current_A"), knee_column(low))
    inputs = tuple(InputTerm(c, 0) for c in columns)
    soc = np.linspace(0.0, 1.0, 11)
    structure = LmnStructure(
        "curve-knee-test",
        inputs=inputs,
        partitions=(PartitionTerm("soc_counted", 0.5),),
        output_order=0,
        n_local_models=3,
        lowpass_time_constants_s=(0.05,),
        knee_soc=0.1,
        ocv_curve=(tuple(soc), tuple(3.0 + 0.8 * soc - 0.3 * np.exp(-soc / 0.1))),
    )
    theta = np.random.default_rng(3).normal(0.0, 0.3, (3, len(columns) + 1))
    lower, upper = np.array([[0.0], [0.3], [0.6]]), np.array([[0.3], [0.6], [1.0]])
    scalers = {**SCALERS, OCV_COLUMN: (2.7, 3.8), KNEE_COLUMN: (0.0, 2.0)}
    scalers |= {knee_column("current_A"): (-40.0, 40.0), knee_column(low): (-40.0, 40.0)}
    net = LocalModelNetwork(inputs, ["soc_counted"], [0.5], 0, scalers, lower, upper, theta, 0.01)
    return LmnCellModel.from_parts(net, structure, 0.0046, None, 0.99)


@pytest.mark.slow
def test_gradient_through_the_ocv_curve_and_the_knee_terms_matches_central_differences():
    model = small_curve_and_knee_model()
    u = _design(seed=6)
    assert _gradient_gap(model, u, 1e-2) < 1e-5
