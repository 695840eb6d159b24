"""Knee terms (Shepherd's polarisation, ``κ = s_0/(SoC + s_0)``): values, columns, structure
checks, and a cell with a known knee recovered exactly, with its analytic steady state."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import (
    KNEE_COLUMN,
    add_features,
    coulomb_count,
    knee_column,
    knee_factor,
)
from nrmm.battery.models.interpret import steady_state
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import LmnStructure, PartitionTerm

S0 = 0.05
CAP = 2.0
DT = 0.1


def test_knee_factor_is_one_at_empty_bounded_below_and_small_when_full():
    k = knee_factor(np.array([0.0, 1.0, -0.025, -1.0, 0.05]), S0)
    np.testing.assert_allclose(k, [1.0, S0 / (1 + S0), 2.0, 2.0, 0.5])
    with pytest.raises(ValueError, match="knee_soc"):
        knee_factor([0.5], 0.0)


def test_knee_columns_are_the_current_like_inputs_times_the_factor():
    i = np.r_[0.0, np.full(99, -3.0)]
    table = pd.DataFrame({"time_s": np.arange(100) * DT, "current_A": i})
    out = add_features(table, DT, CAP, 0.1, None, lowpass_time_constants_s=(5.0,), knee_soc=S0)
    k = knee_factor(coulomb_count(i, DT, CAP, 0.1), S0)
    np.testing.assert_allclose(out[KNEE_COLUMN], k)
    np.testing.assert_allclose(out[knee_column("current_A")], i * k)
    np.testing.assert_allclose(out[knee_column("current_lp_5s")], out["current_lp_5s"] * k)


def _structure(knee_soc=S0, knee=True):
    extra = (InputTerm(KNEE_COLUMN, 0), InputTerm(knee_column("current_A"), 0)) if knee else ()
    return LmnStructure(
        "knee-test",
        inputs=(InputTerm("soc_counted", 0), InputTerm("current_A", 0), *extra),
        partitions=(PartitionTerm("soc_counted", 0.6),),
        output_order=0,
        n_local_models=1,
        knee_soc=knee_soc,
    )


def test_a_knee_column_needs_the_knee_soc_and_old_dicts_stay_as_they_were():
    with pytest.raises(ValueError, match="knee_soc"):
        _structure(knee_soc=None)
    with pytest.raises(ValueError, match="knee_soc: expected > 0, got 'lots'"):
        _structure(knee_soc="lots")
    plain = _structure(knee_soc=None, knee=False)
    assert "knee_soc" not in plain.to_dict()
    structure = _structure()
    assert LmnStructure.from_dict(structure.to_dict()) == structure


def _knee_cell(seed=0, n=40_000):
    """A discharge from SoC 0.45 to about 0 with pulses: v = 3.4 + 0.6 s + 0.02 i
    - 0.1 κ + 0.03 κ i (current positive charging)."""
    rng = np.random.default_rng(seed)
    levels = -rng.uniform(0.0, 6.0, n // 50 + 1)
    i = np.repeat(levels, 50)[:n]
    i[0] = 0.0
    i *= 0.45 * 3600.0 * CAP / (DT * -i.sum())  # ends empty
    soc = coulomb_count(i, DT, CAP, 0.45, 1.0)
    k = knee_factor(soc, S0)
    v = 3.4 + 0.6 * soc + 0.02 * i - 0.1 * k + 0.03 * k * i
    table = pd.DataFrame(
        {"time_s": np.arange(n) * DT, "current_A": i, "voltage_V": v, "temperature_degC": 25.0}
    )
    table.attrs |= {"capacity_Ah": CAP, "soc_start": 0.45}
    return table


SETTINGS = {"refine_iterations": 0, "regularization": 0.0, "coulombic_efficiency": 1.0}


@pytest.fixture(scope="module")
def with_knee():
    return LmnCellModel(_structure(), **SETTINGS).fit(_knee_cell())


@pytest.mark.slow
def test_a_cell_with_a_knee_is_recovered_by_the_knee_terms_and_not_without(with_knee):
    table = _knee_cell()
    without = LmnCellModel(_structure(None, knee=False), **SETTINGS).fit(table)
    v = table["voltage_V"].to_numpy()
    assert np.max(np.abs(with_knee.simulate(table) - v)) < 1e-6
    assert np.sqrt(np.mean((without.simulate(table) - v) ** 2)) > 5e-3
    soc = np.array([0.02, 0.1, 0.3])
    state = steady_state(with_knee, soc, 25.0, -1.0)
    k = knee_factor(soc, S0)
    np.testing.assert_allclose(state["r_int_ohm"], 0.02 + 0.03 * k, rtol=1e-5)
    np.testing.assert_allclose(state["voltage_V"], 3.4 + 0.6 * soc - 0.1 * k, atol=1e-6)


@pytest.mark.slow
def test_the_fuzzy_observer_runs_the_knee_terms_free_run_exactly_and_corrects_a_wrong_start(
    with_knee,
):
    from nrmm.battery.estimation.fuzzy import FuzzySocObserver

    table = _knee_cell(seed=1)  # not the training signal
    observer = FuzzySocObserver(with_knee)
    free = observer.estimate(table, soc_init=0.45, correct=False)
    np.testing.assert_allclose(free.voltage_hat_V, with_knee.simulate(table), atol=1e-9)
    truth = with_knee.features(table)["soc_counted"].to_numpy()
    np.testing.assert_allclose(free.soc_internal, truth, atol=1e-12)
    wrong = observer.estimate(table, soc_init=0.30)  # 15 %-points off
    assert abs(wrong.soc[0] - truth[0]) > 0.1
    assert np.max(np.abs(wrong.soc[-1000:] - truth[-1000:])) < 0.01


def test_the_observer_computes_a_knee_products_base_even_where_the_network_does_not_read_it():
    from types import SimpleNamespace

    from nrmm.battery.estimation.fuzzy import _signal_names

    inputs = [InputTerm(c, 0) for c in ("soc_counted", KNEE_COLUMN, knee_column("current_lp_30s"))]
    net = SimpleNamespace(inputs=inputs, partition_columns=["soc_counted", "temperature_degC"])
    assert _signal_names(net) == (
        KNEE_COLUMN, "current_lp_30s", knee_column("current_lp_30s"), "temperature_degC",
    )  # fmt: skip
