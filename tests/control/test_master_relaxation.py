"""The master's compiled inner relaxation against the same loop written with numpy arrays."""

import math

import numpy as np
import pytest

from nrmm.control.mpc.master import MasterContext, MasterMpcParameters
from nrmm.control.mpc.master_model import _interp, battery_table, linearize, prediction_steps
from nrmm.powertrain import ParallelHybridPlant


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.fixture(scope="module")
def ctx(plant):
    return MasterContext.build(MasterMpcParameters(), plant)


def _numpy_relaxation(fit, table, q_As, eta, soc0, v0, w, t, steps, offset, tol, n_it):
    """The inner loop of section 4.3.5 in array form: (V, iterations, converged, max |ΔV|)."""
    v = np.full(steps.shape, v0)
    per_level = fit.level_currents_A(w, t)
    it, converged, dv = 0, False, math.inf
    for it in range(1, n_it + 1):  # noqa: B007
        current = fit.between_levels_A(per_level, v) + offset
        k_batt = np.where(current > 0, eta[0], eta[1]) * steps / q_As
        soc_end = soc0 + np.cumsum(k_batt * current)
        soc_start = np.clip(np.concatenate([[soc0], soc_end[:-1]]), 0.0, 1.0)
        v_new = (
            np.interp(soc_start, table.soc, table.ocv_V)
            + np.interp(soc_start, table.soc, table.resistance_ohm) * current
        )
        dv = float(np.max(np.abs(v_new - v)))
        v = v_new
        if dv < tol:
            converged = True
            break
    return v, it, converged, dv


@pytest.mark.parametrize(
    ("soc0", "v0", "offset", "n_it"),
    [(0.5, 630.0, 0.0, 10), (0.03, 560.0, 5.0, 10), (0.97, 720.0, -3.0, 2), (0.5, 630.0, 0.0, 0)],
)
def test_relaxation_equals_the_array_form(plant, ctx, soc0, v0, offset, n_it):
    table = battery_table(plant.pack, 25.0)
    steps = prediction_steps(0.25, 100, 250.0)
    rng = np.random.default_rng(7)
    w = rng.uniform(110.0, 200.0, 100)
    t = rng.uniform(-700.0, 700.0, 100)  # currents that move the SoC and cross voltage levels
    eta = (0.99, 1.0)
    lin = linearize(ctx.fit, table, 8.8, eta, soc0, v0, w, t, steps, offset, 0.1, n_it)
    v, it, converged, dv = _numpy_relaxation(
        ctx.fit, table, 8.8 * 3600.0, eta, soc0, v0, w, t, steps, offset, 0.1, n_it
    )
    np.testing.assert_array_equal(lin.voltage_V, v)
    assert (lin.iterations, lin.converged) == (it, converged)
    assert lin.max_delta_V == dv or (math.isinf(dv) and math.isinf(lin.max_delta_V))


def test_interp_follows_numpy():
    xp = np.linspace(0.0, 1.0, 21)
    fp = np.random.default_rng(1).normal(size=21)
    x = np.concatenate([xp, np.random.default_rng(2).uniform(-0.2, 1.2, 200), [np.nan]])
    got = np.array([_interp(float(v), xp, fp) for v in x])
    np.testing.assert_array_equal(got, np.interp(x, xp, fp))
