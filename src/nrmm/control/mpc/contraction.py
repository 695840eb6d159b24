"""The contraction of the master's outer loop (section 4.3.5, Theorem 1, eq. 4.72-4.74).

The outer loop is a fixed-point iteration ``X_k = f(X_{k-1})`` on the ICE power plan
``P_ice,dmd`` (:func:`nrmm.control.mpc.master.master_step`): each iteration re-evaluates the
operating-line speeds and the battery linearisation at the last plan and solves the QP again.
Banach's theorem needs a Lipschitz constant ``L < 1``; the dissertation shows it over the set of
configurations (Fig. 4.7). Each master step records ``‖X_k − X_{k−1}‖₂`` per iteration
(``MasterStatus.outer_step_norms_W``, ``X_0`` the shifted previous plan); this module turns
those norms into the estimates of eq. 4.74.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["contraction_ratios", "lipschitz_estimate"]


def contraction_ratios(step_norms: Sequence[float]) -> np.ndarray:
    """``‖X_{k+1} − X_k‖ / ‖X_k − X_{k−1}‖`` for each pair of successive iterations: an
    estimate of ``L`` from below at each ``k`` (empty with fewer than two steps; a step after
    an exact fixed point, ``0 / 0``, is left out)."""
    norms = np.asarray(step_norms, dtype=float)
    if norms.ndim != 1:
        raise ValueError(f"step_norms: expected a sequence of norms, got shape {norms.shape}")
    if np.any(norms < 0.0) or not np.all(np.isfinite(norms)):
        raise ValueError("step_norms: expected finite norms >= 0")
    before, after = norms[:-1], norms[1:]
    keep = before > 0.0
    return after[keep] / before[keep]


def lipschitz_estimate(step_norms: Sequence[float]) -> float:
    """The largest successive ratio (:func:`contraction_ratios`): ``L`` as the iterations of
    one master step show it (NaN with fewer than two steps). ``< 1`` on every step is the
    empirical form of Fig. 4.7."""
    ratios = contraction_ratios(step_norms)
    return float(ratios.max()) if ratios.size else float("nan")
