"""Local SoC slopes kept at or above zero (``LmnStructure.monotone_soc``).

References: ``scipy.optimize.lsq_linear`` (a bounded least-squares solver) for the constrained
solve, the KKT conditions, and a synthetic cell whose voltage falls with the SoC, where the
constrained fit must hold every local SoC coefficient at zero.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.monotone import nonnegative_least_squares, project_nonnegative
from nrmm.battery.models.structures import GAMMA5, GAMMA5_LOWPASS, LmnStructure

from .conftest import LOCAL_ECM, synthetic_cell


@pytest.mark.parametrize("seed", range(6))
def test_the_constrained_solve_matches_a_bounded_least_squares_solver(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(60, 5))
    b = a @ np.array([-1.5, 0.3, 0.8, -0.2, 0.1]) + 0.1 * rng.normal(size=60)
    theta = nonnegative_least_squares(a.T @ a, a.T @ b, [0])
    lower = np.full(5, -np.inf)
    lower[0] = 0.0
    reference = lsq_linear(a, b, bounds=(lower, np.inf), tol=1e-12).x
    np.testing.assert_allclose(theta, reference, atol=1e-8)
    assert theta[0] == 0.0  # the true coefficient is negative: the bound is active


def test_several_constraints_end_feasible_and_stationary_on_the_free_set():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(80, 6))
    b = a @ np.array([-1.0, -0.5, 0.7, 0.2, -0.3, 0.4]) + 0.05 * rng.normal(size=80)
    h, t = a.T @ a, a.T @ b
    theta = nonnegative_least_squares(h, t, [0, 1, 4])
    assert (theta[[0, 1, 4]] >= 0.0).all()
    gradient = h @ theta - t
    free = [i for i in range(6) if not (i in (0, 1, 4) and theta[i] == 0.0)]
    np.testing.assert_allclose(gradient[free], 0.0, atol=1e-9)


def test_the_projection_clips_only_its_columns():
    theta = np.array([[-1.0, -2.0, 3.0], [0.5, -0.1, -4.0]])
    np.testing.assert_array_equal(
        project_nonnegative(theta, [0, 2]), [[0.0, -2.0, 3.0], [0.5, -0.1, 0.0]]
    )


def test_the_field_is_checked_and_round_trips():
    assert LmnStructure.from_dict(GAMMA5_LOWPASS.to_dict()) == GAMMA5_LOWPASS
    assert "monotone_soc" not in GAMMA5.to_dict()  # older files keep their form
    with pytest.raises(ValueError, match="monotone_soc needs"):
        GAMMA5.with_changes(monotone_soc=True)  # output feedback


@pytest.mark.parametrize("refine_iterations", [0, 3])
def test_a_cell_whose_voltage_falls_with_the_soc_gets_flat_local_slopes(refine_iterations):
    table = synthetic_cell(duration_s=500.0)
    soc = table["soc"].to_numpy()
    table["voltage_V"] -= 1.6 * soc  # OCV 3.3 + 0.8 s becomes 3.3 - 0.8 s
    structure = LOCAL_ECM.with_changes(monotone_soc=True, n_local_models=3)
    fits = {
        flag: LmnCellModel(structure.with_changes(monotone_soc=flag),
                           refine_iterations=refine_iterations, coulombic_efficiency=1.0).fit(table)
        for flag in (False, True)
    }  # fmt: skip
    position = fits[True].network_.parameter_slices()["soc_counted"].start
    free, constrained = (fits[f].network_.theta[:, position] for f in (False, True))
    assert (free < 0.0).all()
    assert (constrained >= 0.0).all()
    assert constrained.max() < 0.02 * np.abs(free).min()  # held at (or next to) zero
    if refine_iterations == 0:  # LOLIMOT alone: exactly on the bound
        np.testing.assert_array_equal(constrained, 0.0)
