"""Record weights in LOLIMOT, the output-error refinement and ``LmnCellModel.fit``.

The independent expectation: a record of weight 2 counts as that record given twice, a record
of weight 0 as a record left out.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.lolimot import Lolimot
from nrmm.battery.models.refine import OutputErrorRefinement

from .conftest import LOCAL_ECM, synthetic_cell

DT = 0.1


def _records(n_samples=3000, seed=0):
    """Two records of y(k) = a y(k-1) + b u(k) + c + noise, (a, b, c) switching at z = 1; the
    second record follows a slightly different system, so their weights matter."""
    rng = np.random.default_rng(seed)
    out = []
    for shift in (0.0, 0.3):
        u = rng.standard_normal(n_samples)
        z = rng.uniform(0.0, 2.0, n_samples)
        a = np.where(z < 1.0, 0.8, 0.5)
        b = np.where(z < 1.0, 0.5 + shift, -0.5)
        y = np.zeros(n_samples)
        for k in range(1, n_samples):
            y[k] = a[k] * y[k - 1] + b[k] * u[k] + 1.0 + shift
        y += 0.05 * rng.standard_normal(n_samples)
        t = np.arange(n_samples) * DT
        out.append(pd.DataFrame({"time_s": t, "u": u, "z": z, "voltage_V": y}))
    return out


def _lolimot():
    return Lolimot(
        [InputTerm("u", 0)], ["z"], [0.5], DT, output_order=1, n_local_models=3, min_weight=10.0
    )


def test_lolimot_weight_two_equals_the_record_given_twice():
    a, b = _records(n_samples=1500)
    weighted = _lolimot().fit([a, b], record_weights=[2.0, 1.0]).network_
    doubled = _lolimot().fit([a, a, b]).network_
    plain = _lolimot().fit([a, b]).network_
    np.testing.assert_allclose(weighted.lower, doubled.lower)
    np.testing.assert_allclose(weighted.upper, doubled.upper)
    np.testing.assert_allclose(weighted.theta, doubled.theta, rtol=1e-9, atol=1e-12)
    assert not np.allclose(weighted.theta, plain.theta, atol=1e-4)


def test_refinement_weight_two_equals_the_record_given_twice():
    a, b = _records(n_samples=1500, seed=1)
    start = _lolimot().fit([a, b]).network_
    weighted = OutputErrorRefinement(max_iterations=3).fit(start, [a, b], (), [2.0, 1.0])
    doubled = OutputErrorRefinement(max_iterations=3).fit(start, [a, a, b])
    assert len(weighted.history_) > 1  # it took steps
    np.testing.assert_allclose(weighted.theta_, doubled.theta_, rtol=1e-7, atol=1e-10)
    assert weighted.history_[-1]["train_rmse_V"] == pytest.approx(
        doubled.history_[-1]["train_rmse_V"], rel=1e-9
    )


TWO_LOCAL_ECMS = LOCAL_ECM.with_changes(n_local_models=2)


def test_cell_model_weight_zero_leaves_the_table_out():
    a, b = synthetic_cell(600.0, seed=1), synthetic_cell(600.0, seed=2, r_discharge=0.04)
    kwargs = {"refine_iterations": 0, "coulombic_efficiency": 1.0}
    weighted = LmnCellModel(TWO_LOCAL_ECMS, **kwargs).fit([a, b], record_weights=[1.0, 0.0])
    alone = LmnCellModel(TWO_LOCAL_ECMS, **kwargs).fit([a])
    np.testing.assert_allclose(weighted.simulate(b), alone.simulate(b), atol=1e-12)
    assert weighted.training_["n_records"] == 1


@pytest.mark.parametrize(
    ("weights", "message"),
    [([1.0], "one weight per table"), ([1.0, -1.0], ">= 0"), ([0.0, 0.0], "not all")],
)
def test_bad_record_weights_are_rejected(weights, message):
    a, b = synthetic_cell(60.0, seed=1), synthetic_cell(60.0, seed=2)
    with pytest.raises(ValueError, match=message):
        LmnCellModel(TWO_LOCAL_ECMS, refine_iterations=0).fit([a, b], record_weights=weights)
    with pytest.raises(ValueError, match=message):
        _lolimot().fit(_records(200), record_weights=weights)
