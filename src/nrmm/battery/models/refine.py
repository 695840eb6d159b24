r"""Output-error refinement of a fitted LMN: minimise the free-run (simulation) error.

The second stage after LOLIMOT (Nelles, *Nonlinear System Identification*, simulation-error
optimisation): LOLIMOT fits each local model on the one-step (series-parallel) error, where the
output lags explain almost everything at high sampling rates, so the slow part of the response
and the steady state are barely determined. Here all local parameters ``ϑ`` (M × p) are refined
on the free-run error

.. math::
    J(\vartheta) = \sum_k \big(\hat y(k;\vartheta) - y(k)\big)^2
        + \lambda \sum_c d_c\, (\vartheta_c - \vartheta_{0,c})^2

(``ϑ_0``: the equation-error solution, ``d = diag(JᵀJ)`` at ``ϑ_0``) by Levenberg-Marquardt.
The sensitivities ``∂ŷ/∂ϑ`` obey the same linear time-varying recursion as the free run
(:func:`nrmm.battery.models.recursion.sensitivity_block`, compiled); ``JᵀJ`` and ``Jᵀe`` are
accumulated block by block, so the ``N × M p`` Jacobian is never held in memory.
``scipy.optimize.least_squares`` needs that full Jacobian (or only Jacobian-vector products,
with which LM/trust-region on ~400 parameters needs far more free runs), which at 10⁶ samples
and ~400 parameters is several GB: hence this hand-written LM on chunked normal equations.

Every step is projected onto the stability bound (:func:`~.stability.project_theta`). A step is
accepted only if it lowers the penalised cost *and* the training free-run error stays at or
below its start, so the training error never ends above its start. Held-out training records
stop the iteration early: the result is the accepted iterate with the lowest held-out error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.models.lmn import OUTPUT_COLUMN, LocalModelNetwork
from nrmm.battery.models.monotone import project_nonnegative
from nrmm.battery.models.recursion import sensitivity_block, solve_ltv_recursion
from nrmm.battery.models.stability import project_theta
from nrmm.battery.models.validity import memberships

__all__ = ["OutputErrorRefinement", "free_run_sse", "sensitivities"]

_BLOCK = 4096


@dataclass
class _Record:
    """One contiguous record, precomputed for repeated free runs (normalised units)."""

    phi: np.ndarray  # validities Φ(k), k >= lag, (N - L, M)
    x_u: np.ndarray  # exogenous regressors, (N - L, p - n)
    y: np.ndarray  # measured output, (N,)
    lag: int
    weight: float = 1.0  # of this record's squared errors

    @classmethod
    def of(cls, net: LocalModelNetwork, frame: pd.DataFrame, weight: float = 1.0) -> _Record:
        lag = net.max_lag
        mu, total = memberships(
            net.partition_matrix(frame)[lag:], net.lower, net.upper, net.k_sigma
        )
        y = net.normalise(OUTPUT_COLUMN, frame[OUTPUT_COLUMN].to_numpy(float))
        return cls(mu / total[:, None], net.exogenous_regressors(frame), y, lag, float(weight))

    def simulate(self, theta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Free run ``ŷ`` (N,) and the blended output coefficients ``a(k)`` (N - L, n)."""
        blended = self.phi @ theta
        a = np.ascontiguousarray(blended[:, :n])
        e = np.einsum("kp,kp->k", self.x_u, blended[:, n:])
        pad_a = np.vstack([np.zeros((self.lag, n)), a])
        pad_e = np.concatenate([np.zeros(self.lag), e])
        return solve_ltv_recursion(pad_a, pad_e, self.y[: self.lag]), a


def free_run_sse(records: Sequence[_Record], theta: np.ndarray, n: int) -> float:
    """Weighted sum of squared free-run errors (normalised units) over the records (each
    record's ``weight``); inf if not finite."""
    total = 0.0
    for rec in records:
        y_hat, _ = rec.simulate(theta, n)
        err = y_hat[rec.lag :] - rec.y[rec.lag :]
        value = float(err @ err)
        if not np.isfinite(value):
            return float("inf")
        total += rec.weight * value
    return total


def _regressor_block(rec: _Record, y_hat: np.ndarray, n: int, rows: slice) -> np.ndarray:
    if n == 0:  # no output feedback: the sensitivity is the validity-weighted regressor
        return rec.x_u[rows]
    ks = np.arange(rows.start, rows.stop) + rec.lag
    lags = np.column_stack([y_hat[ks - j] for j in range(1, n + 1)])
    return np.hstack([lags, rec.x_u[rows]])


def sensitivities(rec: _Record, theta: np.ndarray, n: int) -> np.ndarray:
    """The full Jacobian ``∂ŷ(k)/∂ϑ`` (N - L, M p) of one record (tests; small records only)."""
    y_hat, a = rec.simulate(theta, n)
    m, p = theta.shape
    carry = np.zeros((n, m * p))
    out = np.empty((a.shape[0], m * p))
    regressor = _regressor_block(rec, y_hat, n, slice(0, a.shape[0]))
    sensitivity_block(carry, a, np.ascontiguousarray(rec.phi), regressor, out)
    return out


def _normal_equations(
    records: Sequence[_Record], theta: np.ndarray, n: int, stride: int = 1
) -> tuple[np.ndarray, np.ndarray, float]:
    """``JᵀJ``, ``Jᵀe`` and ``eᵀe`` of the free run, accumulated in blocks of samples.

    With ``stride > 1``, ``JᵀJ`` is estimated from every ``stride``-th sample (scaled by
    ``stride``): the Gauss-Newton matrix only shapes the step, while the gradient ``Jᵀe`` and
    every accepted step's cost use all samples. The sensitivities are always propagated through
    every sample (the recursion needs them)."""
    from scipy.linalg.blas import dsyrk

    m, p = theta.shape
    size = m * p
    jtj = np.zeros((size, size), order="F")
    jte = np.zeros(size)
    sse = 0.0
    out = np.empty((_BLOCK, size))
    for rec in records:
        y_hat, a = rec.simulate(theta, n)
        err = y_hat[rec.lag :] - rec.y[rec.lag :]
        sse += rec.weight * float(err @ err)
        carry = np.zeros((n, size))
        for start in range(0, a.shape[0], _BLOCK):
            rows = slice(start, min(start + _BLOCK, a.shape[0]))
            count = rows.stop - rows.start
            block = out[:count]
            regressor = _regressor_block(rec, y_hat, n, rows)
            sensitivity_block(carry, a[rows], np.ascontiguousarray(rec.phi[rows]), regressor, block)
            jtj = dsyrk(
                stride * rec.weight, block[::stride], beta=1.0, c=jtj, trans=1, lower=0,
                overwrite_c=1,
            )  # fmt: skip
            jte += rec.weight * (block.T @ err[rows])
    upper = np.triu(jtj)
    return upper + np.triu(upper, 1).T, jte, sse


class OutputErrorRefinement:
    """Levenberg-Marquardt on the free-run error, from (and regularised towards) a fitted LMN.

    Parameters
    ----------
    stability_bound
        ``ρ_max``: every step is projected onto ``Σ_j |a_ij| ≤ ρ_max``; ``None``: no bound.
    max_iterations
        Most Jacobian evaluations (each one pass over the training records).
    regularization
        ``λ`` of the pull towards the start parameters (relative to ``diag(JᵀJ)``).
    patience
        Stop after this many accepted steps without a lower held-out error.
    hessian_stride
        Estimate ``JᵀJ`` from every ``hessian_stride``-th sample (see :func:`_normal_equations`);
        the gradient and the accepted costs always use every sample.
    nonnegative
        Positions in ``ϑ`` kept ``≥ 0`` in every local model (projected after each step;
        :mod:`nrmm.battery.models.monotone`).
    """

    def __init__(
        self,
        stability_bound: float | None = None,
        max_iterations: int = 20,
        regularization: float = 1e-7,
        patience: int = 3,
        hessian_stride: int = 1,
        nonnegative: Sequence[int] = (),
    ) -> None:
        if stability_bound is not None and not 0.0 < stability_bound < 1.0:
            raise ValueError(f"stability_bound: expected 0 < ρ_max < 1, got {stability_bound}")
        if int(max_iterations) != max_iterations or max_iterations < 0:
            raise ValueError(f"max_iterations: expected an integer >= 0, got {max_iterations}")
        if not regularization >= 0.0:
            raise ValueError(f"regularization: expected >= 0, got {regularization}")
        self.stability_bound = stability_bound
        self.max_iterations = int(max_iterations)
        self.regularization = float(regularization)
        self.patience = int(patience)
        if int(hessian_stride) != hessian_stride or hessian_stride < 1:
            raise ValueError(f"hessian_stride: expected an integer >= 1, got {hessian_stride}")
        self.hessian_stride = int(hessian_stride)
        self.nonnegative = tuple(int(i) for i in nonnegative)

    def fit(
        self,
        network: LocalModelNetwork,
        frames: Sequence[pd.DataFrame],
        check_frames: Sequence[pd.DataFrame] = (),
        record_weights: Sequence[float] | None = None,
        check_weights: Sequence[float] | None = None,
    ) -> OutputErrorRefinement:
        """Refine ``network`` on ``frames``; ``check_frames`` (held-out) stop it early.

        ``record_weights`` and ``check_weights`` (one per frame, default 1) weight each frame's
        squared errors in the cost, its gradient and the held-out error (the RMSEs in
        ``history_`` are weighted means).

        Sets ``network_`` (the refined network) and ``history_`` (one dict per accepted step:
        ``iteration, damping, train_rmse_V, check_rmse_V``).
        """
        if not frames:
            raise ValueError("refine: expected at least one training record")
        n = network.output_order
        train = [_Record.of(network, f, w) for f, w in _weighted(frames, record_weights)]
        check = [_Record.of(network, f, w) for f, w in _weighted(check_frames, check_weights)]
        theta0 = network.theta.copy()
        theta0 = self._project(theta0, n)
        scale = network.scalers[OUTPUT_COLUMN][1] - network.scalers[OUTPUT_COLUMN][0]
        counts = tuple(sum(r.weight * (r.y.size - r.lag) for r in rs) for rs in (train, check))

        def rmse(sse: float, count: float) -> float | None:
            return float(np.sqrt(sse / count)) * scale if count else None

        theta = theta0.copy()
        start_sse = free_run_sse(train, theta, n)
        if not np.isfinite(start_sse):
            raise ValueError(
                "refine: the start model's free run is not finite on the training records; "
                "estimate it under a stability bound"
            )
        check_sse = free_run_sse(check, theta, n) if check else 0.0
        best = (check_sse, theta.copy())
        self.history_: list[dict[str, Any]] = [
            {
                "iteration": 0,
                "damping": None,
                "train_rmse_V": rmse(start_sse, counts[0]),
                "check_rmse_V": rmse(check_sse, counts[1]),
            }
        ]
        damping, stale, weights = 1e-6, 0, None
        sse = start_sse
        for iteration in range(1, self.max_iterations + 1):
            jtj, jte, sse = _normal_equations(train, theta, n, self.hessian_stride)
            if weights is None:  # d = diag(JᵀJ) at the start, floored for unseen parameters
                diag = np.diag(jtj)
                weights = np.maximum(diag, 1e-9 * max(float(diag.max()), 1e-300))
            step = self._step(jtj, jte, theta, theta0, weights, damping, sse, train, start_sse, n)
            if step is None:
                break
            theta, sse, damping = step
            check_sse = free_run_sse(check, theta, n) if check else 0.0
            self.history_.append(
                {
                    "iteration": iteration,
                    "damping": damping,
                    "train_rmse_V": rmse(sse, counts[0]),
                    "check_rmse_V": rmse(check_sse, counts[1]),
                }
            )
            if not check or check_sse < best[0]:
                best, stale = (check_sse, theta.copy()), 0
            else:
                stale += 1
                if stale >= self.patience:
                    break
        self.theta_ = best[1]
        self.network_ = _with_theta(network, best[1])
        return self

    def _project(self, theta: np.ndarray, n: int) -> np.ndarray:
        """Onto the stability bound and the sign constraints."""
        if self.stability_bound is not None:
            theta = project_theta(theta, n, self.stability_bound)
        return project_nonnegative(theta, self.nonnegative)

    def _step(self, jtj, jte, theta, theta0, weights, damping, sse, train, start_sse, n):
        """One LM step: raise the damping until a step is accepted (or give up: None)."""
        lam = self.regularization
        flat, flat0 = theta.reshape(-1), theta0.reshape(-1)
        penalty = lam * float(weights @ (flat - flat0) ** 2)
        hessian = jtj + lam * np.diag(weights)
        gradient = jte + lam * weights * (flat - flat0)
        for _ in range(10):
            lhs = hessian + damping * np.diag(np.diag(hessian))
            try:
                delta = -np.linalg.solve(lhs, gradient)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            candidate = (flat + delta).reshape(theta.shape)
            candidate = self._project(candidate, n)
            new_sse = free_run_sse(train, candidate, n)
            new_penalty = lam * float(weights @ (candidate.reshape(-1) - flat0) ** 2)
            if new_sse + new_penalty < sse + penalty and new_sse <= start_sse:
                improvement = (sse + penalty - new_sse - new_penalty) / max(sse + penalty, 1e-300)
                if improvement < 1e-7:
                    return None
                return candidate, new_sse, max(damping / 10.0, 1e-12)
            damping *= 10.0
        return None


def _weighted(
    frames: Sequence[pd.DataFrame], weights: Sequence[float] | None
) -> list[tuple[pd.DataFrame, float]]:
    if weights is None:
        return [(f, 1.0) for f in frames]
    values = [float(w) for w in weights]
    if len(values) != len(frames) or not all(np.isfinite(w) and w >= 0.0 for w in values):
        raise ValueError(
            f"refine: expected one finite weight >= 0 per frame ({len(frames)}), got {values}"
        )
    return list(zip(frames, values, strict=True))


def _with_theta(net: LocalModelNetwork, theta: np.ndarray) -> LocalModelNetwork:
    return LocalModelNetwork(
        net.inputs,
        net.partition_columns,
        net.k_sigma,
        net.output_order,
        net.scalers,
        net.lower,
        net.upper,
        theta,
        net.dt_s,
    )
