r"""A stability bound for the *blended* LMN free run, and its enforcement during estimation.

The free run of an LMN is ``y(k) = Σ_j a_j(k) y(k-j) + e(k)`` with ``a_j(k) = Σ_i Φ_i(k) a_ij``
and ``Σ_i Φ_i(k) = 1``, ``Φ_i ≥ 0`` (eq. 2.3-2.4). Stable local models do not make this
time-varying recursion stable. A bound that does:

.. math:: \sum_{j=1}^{n} |a_{ij}| \le \rho_{max} < 1 \quad \text{for every local model } i

Then ``Σ_j |a_j(k)| ≤ Σ_i Φ_i(k) Σ_j |a_ij| ≤ ρ_max`` at every sample (the triangle inequality
over a convex combination), so ``|y(k)| ≤ ρ_max max_j |y(k-j)| + |e(k)|``: for bounded
``e`` the output stays below ``max(|y_init|, max|e| / (1 - ρ_max))`` whatever the validities do.

``ρ_max`` is the largest pole a local model may have, so the default comes from the slowest time
constant the output recursion should represent (:func:`default_stability_bound`); slower
dynamics are carried by the exogenous inputs (SoC, relaxation input).

Enforcement: :func:`constrained_least_squares` solves the local (weighted, regularised) least
squares problem under the bound (LOLIMOT's estimation step); :func:`project_theta` is the
Euclidean projection applied after every step of the output-error refinement.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DEFAULT_SLOWEST_TIME_CONSTANT_S",
    "constrained_least_squares",
    "default_stability_bound",
    "project_l1_ball",
    "project_theta",
    "stability_margin",
]

DEFAULT_SLOWEST_TIME_CONSTANT_S = 100.0


def default_stability_bound(
    dt_s: float, slowest_time_constant_s: float = DEFAULT_SLOWEST_TIME_CONSTANT_S
) -> float:
    """``ρ_max = exp(-dt_s / τ_slowest)``: the pole of a first-order lag of ``τ_slowest``."""
    if not dt_s > 0.0 or not slowest_time_constant_s > 0.0:
        raise ValueError(
            f"expected dt_s > 0 and slowest_time_constant_s > 0, got {dt_s}, "
            f"{slowest_time_constant_s}"
        )
    return float(np.exp(-dt_s / slowest_time_constant_s))


def stability_margin(theta: np.ndarray, output_order: int, bound: float) -> float:
    """``bound - max_i Σ_j |a_ij|``: negative when a local model violates the bound."""
    l1 = np.abs(np.atleast_2d(theta)[:, :output_order]).sum(axis=1)
    return float(bound - l1.max())


def project_l1_ball(v: np.ndarray, radius: float) -> np.ndarray:
    """Euclidean projection of ``v`` onto ``{x : ‖x‖₁ ≤ radius}`` (Duchi et al., ICML 2008)."""
    v = np.asarray(v, float)
    if np.abs(v).sum() <= radius:
        return v.copy()
    u = np.sort(np.abs(v))[::-1]
    cumulative = np.cumsum(u)
    index = np.arange(1, u.size + 1)
    k = np.flatnonzero(u - (cumulative - radius) / index > 0.0)[-1]
    shift = (cumulative[k] - radius) / (k + 1.0)
    return np.sign(v) * np.maximum(np.abs(v) - shift, 0.0)


def project_theta(theta: np.ndarray, output_order: int, bound: float) -> np.ndarray:
    """Every local model's output coefficients projected onto the bound, shape (M, p)."""
    out = np.array(theta, float, copy=True)
    for row in out:
        row[:output_order] = project_l1_ball(row[:output_order], bound)
    return out


def constrained_least_squares(
    hessian: np.ndarray, gradient_rhs: np.ndarray, output_order: int, bound: float
) -> np.ndarray:
    r"""``argmin ½ ϑᵀ H ϑ − bᵀ ϑ`` subject to ``Σ_{j<n} |ϑ_j| ≤ bound`` (H positive definite).

    The parameters other than the ``n`` output coefficients are eliminated exactly
    (``ϑ_b = H_bb⁻¹ (b_b − H_ba a)``), leaving a strictly convex problem in ``a`` on the
    ℓ1 ball, which is written with ``a = a⁺ − a⁻``, ``a^± ≥ 0``, ``Σ (a⁺ + a⁻) ≤ bound`` and
    solved by SLSQP (scipy): a small, smooth, convex QP with linear constraints.
    """
    from scipy.optimize import minimize

    h = np.asarray(hessian, float)
    b = np.asarray(gradient_rhs, float)
    free = np.linalg.solve(h, b)
    n = int(output_order)
    if np.abs(free[:n]).sum() <= bound:
        return free
    h_aa, h_ab, h_bb = h[:n, :n], h[:n, n:], h[n:, n:]
    if h_bb.size:
        solve_bb = np.linalg.solve(h_bb, np.column_stack([b[n:], h_ab.T]))
        schur = h_aa - h_ab @ solve_bb[:, 1:]
        linear = b[:n] - h_ab @ solve_bb[:, 0]
    else:
        schur, linear = h_aa, b[:n]
    scale = 1.0 / max(float(np.abs(schur).max()), 1e-300)
    s, c = schur * scale, linear * scale

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        a = x[:n] - x[n:]
        grad = s @ a - c
        return 0.5 * float(a @ s @ a) - float(c @ a), np.concatenate([grad, -grad])

    start = project_l1_ball(free[:n], bound)
    x0 = np.concatenate([np.maximum(start, 0.0), np.maximum(-start, 0.0)])
    constraint = {
        "type": "ineq",
        "fun": lambda x: bound - x.sum(),
        "jac": lambda x: -np.ones_like(x),
    }
    result = minimize(
        objective,
        x0,
        jac=True,
        method="SLSQP",
        bounds=[(0.0, None)] * (2 * n),
        constraints=[constraint],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    a = project_l1_ball(result.x[:n] - result.x[n:], bound)
    if h_bb.size:
        rest = np.linalg.solve(h_bb, b[n:] - h_ab.T @ a)
        return np.concatenate([a, rest])
    return a
