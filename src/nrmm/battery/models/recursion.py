r"""The linear time-varying output recursion behind every free-run simulation, solved fast.

Once the validities of an LMN are known (they depend on exogenous signals only), its free run
(eq. 2.1-2.3 with the output fed back) is the scalar recursion

.. math:: y(k) = \sum_{j=1}^{n} a_j(k)\, y(k-j) + e(k)

with interpolated coefficients ``a_j(k) = Σ_i Φ_i(k) a_{j,i}`` and exogenous part ``e(k)``.
A Python loop over ``k`` costs microseconds per sample, so the loop is compiled with numba
(:func:`solve_ltv_recursion`, the default; nanoseconds per sample). The same module compiles
the output-error sensitivities (:func:`sensitivity_block`): the derivative of the free run with
respect to a local parameter obeys the same recursion with another input.

The numpy alternative (``chunk=L``), kept as an independent check of the compiled loop: the
record is cut into ``C`` chunks of ``L`` samples and

1. all chunks are stepped *together* (numpy over the chunk axis) for ``L`` steps, each chunk
   from a zero state with ``e`` (the particular response) and from the ``n`` unit states
   without ``e`` (the homogeneous responses);
2. the true start state of each chunk is carried from chunk to chunk (``C`` small
   ``n × n`` products);
3. every output is the particular response plus the homogeneous responses weighted by its
   chunk's start state (superposition: the recursion is linear in its state).

The result equals the sequential recursion up to rounding, for ``L·C`` python-level steps of
``~√N`` each instead of ``N``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_NEGLIGIBLE = 1e-18  # local models below this fraction of the largest membership are skipped

__all__ = [
    "lmn_free_run",
    "sensitivity_block",
    "solve_ltv_recursion",
    "solve_ltv_recursion_loop",
]


def solve_ltv_recursion(
    a: np.ndarray, e: np.ndarray, y_init: np.ndarray, chunk: int | None = None
) -> np.ndarray:
    """Solve ``y(k) = Σ_j a[k, j-1] y(k-j) + e[k]`` for ``k >= len(y_init)``.

    Parameters
    ----------
    a
        Coefficients, shape (N, n).
    e
        Exogenous part, shape (N,).
    y_init
        The first ``s >= n`` outputs, given (``y[:s] = y_init``); rows ``< s`` of ``a``, ``e``
        are not used.
    chunk
        Solve chunk-parallel in numpy with chunks of ``L`` samples (``0``: about ``√N``)
        instead of the compiled sequential loop (the default, ``None``).

    Returns
    -------
    numpy.ndarray
        ``y``, shape (N,).
    """
    a, e, y_init = _check(a, e, y_init)
    n_samples, order = a.shape
    start = y_init.size
    y = np.empty(n_samples)
    y[:start] = y_init
    count = n_samples - start
    if count <= 0:
        return y
    if chunk is None:
        _ltv_loop(np.ascontiguousarray(a), e, y, start)
        return y
    length = max(order, chunk if chunk > 0 else int(math.sqrt(count)) + 1)
    n_chunks = -(-count // length)
    pad = n_chunks * length - count
    a_c = np.concatenate([a[start:], np.zeros((pad, order))]).reshape(n_chunks, length, order)
    e_c = np.concatenate([e[start:], np.zeros(pad)]).reshape(n_chunks, length)

    # 1. particular (row 0) and homogeneous (rows 1..n) responses of all chunks at once;
    #    state = [y(k-1) ... y(k-n)]
    state = np.zeros((n_chunks, order + 1, order))
    state[:, 1:, :] = np.eye(order)[None, :, :]
    out = np.empty((n_chunks, length, order + 1))
    for t in range(length):
        new = np.einsum("cj,cmj->cm", a_c[:, t, :], state)
        new[:, 0] += e_c[:, t]
        out[:, t, :] = new
        state = np.concatenate([new[:, :, None], state[:, :, :-1]], axis=2)
    particular, homogeneous = out[:, :, 0], out[:, :, 1:]

    # 2. carry the start state from chunk to chunk
    starts = np.empty((n_chunks, order))
    s = y_init[::-1][:order].copy()
    tail = slice(length - order, length)
    for c in range(n_chunks):
        starts[c] = s
        s = (particular[c, tail] + homogeneous[c, tail] @ s)[::-1]

    # 3. superposition
    full = particular + np.einsum("ctm,cm->ct", homogeneous, starts)
    y[start:] = full.reshape(-1)[:count]
    return y


def solve_ltv_recursion_loop(a: np.ndarray, e: np.ndarray, y_init: np.ndarray) -> np.ndarray:
    """The same recursion as a plain sequential loop (reference for tests; slow)."""
    a, e, y_init = _check(a, e, y_init)
    n_samples, order = a.shape
    y = np.empty(n_samples)
    y[: y_init.size] = y_init
    for k in range(y_init.size, n_samples):
        y[k] = np.dot(a[k], y[k - order : k][::-1]) + e[k]
    return y


@njit(cache=True, nogil=True)
def _ltv_loop(a: np.ndarray, e: np.ndarray, y: np.ndarray, start: int) -> None:
    order = a.shape[1]
    for k in range(start, y.size):
        acc = e[k]
        for j in range(order):
            acc += a[k, j] * y[k - 1 - j]
        y[k] = acc


@njit(cache=True, nogil=True)
def sensitivity_block(
    carry: np.ndarray, a: np.ndarray, phi: np.ndarray, regressor: np.ndarray, out: np.ndarray
) -> None:
    r"""Sensitivities of the free run to every local parameter, for one block of samples.

    With ``ŷ(k) = Σ_j a_j(k) ŷ(k-j) + Σ_i Φ_i(k) φ(k)ᵀ ϑ_i`` (eq. 2.1-2.3, the simulated
    outputs in ``φ``), the derivative ``s_il(k) = ∂ŷ(k)/∂ϑ_il`` obeys

    .. math:: s_{il}(k) = \sum_j a_j(k)\, s_{il}(k-j) + \Phi_i(k)\, \varphi_l(k)

    Parameters (rows are the samples of the block, columns ``i·p + l``)
    ----------
    carry
        ``s`` of the ``n`` samples before the block, most recent first, shape (n, M·p);
        updated in place to the block's last ``n`` rows.
    a
        Blended output coefficients ``a_j(k)``, shape (B, n).
    phi
        Validities ``Φ_i(k)``, shape (B, M).
    regressor
        ``φ(k)`` with the simulated outputs, shape (B, p).
    out
        Written: the sensitivities, shape (B, M·p).
    """
    order = a.shape[1]
    n_models, p = phi.shape[1], regressor.shape[1]
    n_rows, size = a.shape[0], out.shape[1]
    for r in range(n_rows):  # contiguous inner loops over the columns (vectorised)
        row = out[r]
        for i in range(n_models):
            w = phi[r, i]
            base = i * p
            for l_ in range(p):
                row[base + l_] = w * regressor[r, l_]
        for j in range(order):
            back = r - 1 - j
            source = out[back] if back >= 0 else carry[j - r]
            coefficient = a[r, j]
            for col in range(size):
                row[col] += coefficient * source[col]
    if n_rows >= order:
        for j in range(order):
            carry[j, :] = out[n_rows - 1 - j, :]
    else:
        for j in range(order - 1, n_rows - 1, -1):
            carry[j, :] = carry[j - n_rows, :]
        for j in range(n_rows):
            carry[j, :] = out[n_rows - 1 - j, :]


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract", "nsz", "arcp"})
def lmn_free_run(
    z: np.ndarray,
    centers: np.ndarray,
    inv_sigmas: np.ndarray,
    dim_start: np.ndarray,
    factor_index: np.ndarray,
    theta: np.ndarray,
    inputs: np.ndarray,
    term_column: np.ndarray,
    term_lag: np.ndarray,
    y: np.ndarray,
    lag: int,
) -> None:
    """The LMN free run (eq. 2.1-2.6) in one compiled pass, written into ``y``.

    The Gaussian memberships factor over the partition dimensions,
    ``μ_i(k) = Π_d g_d(k; c_id, σ_id)``, and the partitions share few distinct ``(c, σ)`` per
    dimension: ``centers``, ``inv_sigmas`` (U,) list them, dimension ``d`` owning
    ``dim_start[d] : dim_start[d+1]``, and ``factor_index[i, d]`` is model ``i``'s factor in
    dimension ``d``. Each sample evaluates its U factors once, each dimension's block shifted
    by its maximum (a common factor of all ``μ_i``: ``Φ`` is unchanged). A sample whose
    memberships all underflow is recomputed in the log domain, shifted by the overall maximum.
    Local models whose membership is below 1e-18 of the largest are left out of the sum.

    ``z`` (N, φ) are the normalised partition variables, ``inputs`` (N, q) the normalised input
    columns; regressor column ``n + l`` is ``inputs[k − term_lag[l], term_column[l]]``
    (``term_column[l] < 0``: the bias 1). ``y[:lag]`` holds the initial outputs.
    """
    n_samples = y.size
    n_models, p = theta.shape
    n_dims = factor_index.shape[1]
    n_out = p - term_column.size
    phi = np.empty(p)
    mu = np.empty(n_models)
    log_f = np.empty(centers.size)
    factor = np.empty(centers.size)
    for k in range(lag, n_samples):
        for d in range(n_dims):
            best = -np.inf
            for u in range(dim_start[d], dim_start[d + 1]):
                r = (z[k, d] - centers[u]) * inv_sigmas[u]
                log_f[u] = -0.5 * r * r
                best = max(best, log_f[u])
            for u in range(dim_start[d], dim_start[d + 1]):
                log_f[u] -= best
                factor[u] = np.exp(log_f[u])
        for j in range(n_out):
            phi[j] = y[k - 1 - j]
        for l_ in range(term_column.size):
            c = term_column[l_]
            phi[n_out + l_] = inputs[k - term_lag[l_], c] if c >= 0 else 1.0
        total = 0.0
        largest = 0.0
        for i in range(n_models):
            w = 1.0
            for d in range(n_dims):
                w *= factor[factor_index[i, d]]
            mu[i] = w
            total += w
            largest = max(largest, w)
        if not total > 1e-280:  # every membership underflowed: exact log-domain fallback
            best = -np.inf
            for i in range(n_models):
                acc = 0.0
                for d in range(n_dims):
                    acc += log_f[factor_index[i, d]]
                mu[i] = acc
                best = max(best, acc)
            total = 0.0
            largest = 1.0
            for i in range(n_models):
                mu[i] = np.exp(mu[i] - best)
                total += mu[i]
        # Σ_i μ_i (ϑ_i · φ): one contiguous dot product per local model that matters
        negligible = _NEGLIGIBLE * largest
        out = 0.0
        for i in range(n_models):
            w = mu[i]
            if w <= negligible:
                continue
            local = 0.0
            for l_ in range(p):
                local += theta[i, l_] * phi[l_]
            out += w * local
        y[k] = out / total


def _check(a: np.ndarray, e: np.ndarray, y_init: np.ndarray) -> tuple[np.ndarray, ...]:
    a = np.asarray(a, float)
    e = np.asarray(e, float)
    y_init = np.atleast_1d(np.asarray(y_init, float))
    if a.ndim != 2 or e.shape != (a.shape[0],):
        raise ValueError(
            f"expected a of shape (N, n) and e of shape (N,), got {a.shape}, {e.shape}"
        )
    if y_init.ndim != 1 or y_init.size < a.shape[1]:
        raise ValueError(
            f"y_init: expected at least n = {a.shape[1]} initial outputs, got {y_init.size}"
        )
    return a, e, y_init
