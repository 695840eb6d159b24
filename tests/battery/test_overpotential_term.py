"""The Butler-Volmer-shaped current term ``I0·asinh(I/I0)``: its values and slope, a structure
field that is checked and round-trips, the fit of a cell whose overpotential has that shape, the
fuzzy observer's free run and the DoE gradient through it.

References: the closed forms (odd, linear below I0, logarithmic above), central differences, the
known cell ``v = 3.3 + 0.4 s + R0 i + Rct·I0·asinh(i/I0)`` and the model's own free run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import (
    OVERPOTENTIAL_COLUMN,
    SOC_COLUMN,
    coulomb_count,
    overpotential_current,
    overpotential_slope,
)
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import GAMMA5, GAMMA5_BV, LmnStructure, PartitionTerm

from .test_doe import _design, _gradient_gap

I0, CAP, DT = 2.5, 2.0, 0.1
R0, RCT = 0.01, 0.03


def _structure(with_term: bool) -> LmnStructure:
    extra = (InputTerm(OVERPOTENTIAL_COLUMN, 0),) if with_term else ()
    return LmnStructure(
        "bv-test",
        inputs=(InputTerm(SOC_COLUMN, 0), InputTerm("current_A", 0), *extra),
        partitions=(PartitionTerm(SOC_COLUMN, 0.6),),
        output_order=0,
        n_local_models=1,
        overpotential_scale_A=I0 if with_term else None,
    )


def _cell(seed: int, n: int = 20_000) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    i = np.repeat(rng.uniform(-30.0, 20.0, n // 20 + 1), 20)[:n]
    soc = coulomb_count(i, DT, CAP, 0.8, 1.0)
    v = 3.3 + 0.4 * soc + R0 * i + RCT * I0 * np.arcsinh(i / I0)
    table = pd.DataFrame(
        {"time_s": np.arange(n) * DT, "current_A": i, "voltage_V": v, "temperature_degC": 25.0}
    )
    table.attrs |= {"capacity_Ah": CAP, "soc_start": 0.8}
    return table


def _fit(with_term: bool) -> LmnCellModel:
    return LmnCellModel(
        _structure(with_term), refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0
    ).fit(_cell(0))


def test_the_term_is_odd_linear_below_its_scale_and_logarithmic_above():
    i = np.array([-1e-3, 1e-3, -400.0, 400.0])
    value = overpotential_current(i, I0)
    np.testing.assert_allclose(value[:2], i[:2], rtol=1e-6)  # asinh(x) = x for small x
    assert value[2] == pytest.approx(-value[3])
    assert value[3] == pytest.approx(I0 * np.log(2 * 400.0 / I0), rel=1e-4)
    x = np.linspace(-50.0, 50.0, 41)
    h = 1e-5
    fd = (overpotential_current(x + h, I0) - overpotential_current(x - h, I0)) / (2 * h)
    np.testing.assert_allclose(overpotential_slope(x, I0), fd, rtol=1e-7)
    with pytest.raises(ValueError, match="positive current"):
        overpotential_current(i, 0.0)


def test_the_structure_field_is_checked_and_round_trips():
    assert LmnStructure.from_dict(GAMMA5_BV.to_dict()) == GAMMA5_BV
    assert "overpotential_scale_A" not in GAMMA5.to_dict()  # older files keep their form
    with pytest.raises(ValueError, match="needs overpotential_scale_A"):
        GAMMA5_BV.with_changes(overpotential_scale_A=None)
    with pytest.raises(ValueError, match="overpotential_scale_A: expected > 0"):
        GAMMA5_BV.with_changes(overpotential_scale_A=-1.0)


@pytest.mark.slow
def test_a_cell_with_that_overpotential_is_recovered_only_with_the_term(tmp_path):
    from nrmm.battery.models.io import load_model, save_model

    check = _cell(7)
    v = check["voltage_V"].to_numpy()
    with_term, without = _fit(True), _fit(False)
    rmse = {
        name: float(np.sqrt(np.mean((m.simulate(check) - v) ** 2)))
        for name, m in (("with", with_term), ("without", without))
    }
    assert rmse["with"] < 1e-4  # the cell lies in the model class
    assert rmse["without"] > 20 * rmse["with"] + 1e-3
    loaded = load_model(save_model(with_term, tmp_path / "bv.json"))
    assert loaded.structure_.overpotential_scale_A == I0
    np.testing.assert_array_equal(loaded.simulate(check), with_term.simulate(check))


@pytest.mark.slow
def test_the_fuzzy_observer_runs_the_term_free_exactly():
    from nrmm.battery.estimation.fuzzy import FuzzySocObserver

    model = _fit(True)
    table = _cell(3, 5_000)
    free = FuzzySocObserver(model).estimate(table, soc_init=0.8, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, model.simulate(table), rtol=0.0, atol=1e-9)


@pytest.mark.slow
def test_the_doe_gradient_through_the_term_matches_central_differences():
    model = _fit(True)
    model.capacity_Ah_ = 0.0046  # a small cell: the SoC moves within the short sequence
    assert _gradient_gap(model, _design(seed=6), prior=1e-2) < 1e-5


def _lowpass_cell(seed: int, n: int = 20_000, temperature_degC: float = 25.0) -> pd.DataFrame:
    """``v = 3.3 + 0.4 s + R0 i + Rct·I0·asinh(i/I0) + Σ R_τ i_τ``, τ = 0.3/3/30/300 s."""
    from nrmm.battery.models.features import lowpass_current

    table = _cell(seed, n)
    i = table["current_A"].to_numpy()
    resistances = {0.3: 0.004, 3.0: 0.006, 30.0: 0.008, 300.0: 0.01}
    table["voltage_V"] += sum(r * lowpass_current(i, DT, tau) for tau, r in resistances.items())
    table["temperature_degC"] = temperature_degC
    return table


@pytest.mark.slow
def test_gamma5_lowpass_recovers_a_cell_in_its_class_and_the_observer_runs_it():
    from nrmm.battery.estimation.fuzzy import FuzzySocObserver
    from nrmm.battery.models.structures import GAMMA5_LOWPASS

    train = [_lowpass_cell(0, temperature_degC=15.0), _lowpass_cell(1, temperature_degC=35.0)]
    model = LmnCellModel(
        GAMMA5_LOWPASS.with_changes(n_local_models=6),
        refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0,
    ).fit(train)  # fmt: skip
    assert model.network_.output_order == 0  # no feedback: stable by construction
    check = _lowpass_cell(7, 5_000, temperature_degC=25.0)
    err = model.simulate(check) - check["voltage_V"].to_numpy()
    assert np.max(np.abs(err)) < 1e-6
    free = FuzzySocObserver(model).estimate(check, soc_init=0.8, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, model.simulate(check), rtol=0.0, atol=1e-9)
