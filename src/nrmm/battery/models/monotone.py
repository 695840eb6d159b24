"""A monotone SoC response: local models whose SoC coefficient is kept at or above zero.

Every cell's open-circuit voltage rises with its SoC, so a local model of a network without
output feedback whose voltage falls with the SoC is an artefact of the blend (the validities
vary with the SoC too, so the network can fit the data with local slopes of either sign). The
fuzzy observer corrects the SoC through each local model's slope (section 3.3): a negative one
turns its correction round. With ``LmnStructure.monotone_soc`` the SoC coefficient of every
local model is estimated under ``ϑ_SoC ≥ 0``:

* in LOLIMOT's local least squares, exactly (:func:`nonnegative_least_squares`: one
  inequality on a convex quadratic; if the unconstrained optimum violates it, the optimum lies
  on ``ϑ_SoC = 0``, a linear equality solved in closed form);
* in the output-error refinement, by projection after each step (:func:`project_nonnegative`,
  the exact projection onto a box).

Hand-written: ``scipy.optimize.lsq_linear`` bounds a least-squares problem given as a design
matrix, while LOLIMOT holds the normal equations of millions of samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["nonnegative_least_squares", "project_nonnegative"]


def nonnegative_least_squares(
    hessian: np.ndarray, target: np.ndarray, indices: Sequence[int]
) -> np.ndarray:
    """``argmin ½ ϑᵀHϑ - tᵀϑ`` subject to ``ϑ_i ≥ 0`` for ``i`` in ``indices`` (``H`` positive
    definite). Exact for one index; for several, an active set that fixes the most negative
    coefficient at zero and re-solves until none is negative (a feasible point that is optimal
    on its active set)."""
    p = hessian.shape[0]
    fixed: list[int] = []
    theta = np.linalg.solve(hessian, target)
    while True:
        negative = [i for i in indices if i not in fixed and theta[i] < 0.0]
        if not negative:
            return theta
        fixed.append(min(negative, key=lambda i: theta[i]))
        free = np.setdiff1d(np.arange(p), fixed)
        theta = np.zeros(p)
        theta[free] = np.linalg.solve(hessian[np.ix_(free, free)], target[free])


def project_nonnegative(theta: np.ndarray, indices: Sequence[int]) -> np.ndarray:
    """``theta`` (one row per local model) with the columns ``indices`` clipped at zero."""
    out = np.array(theta, dtype=float, copy=True)
    if len(indices):
        out[:, list(indices)] = np.maximum(out[:, list(indices)], 0.0)
    return out
