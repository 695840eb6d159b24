r"""The linear time-varying output recursion behind every free-run simulation, solved fast.

Once the validities of an LMN are known (they depend on exogenous signals only), its free run
(eq. 2.1-2.3 with the output fed back) is the scalar recursion

.. math:: y(k) = \sum_{j=1}^{n} a_j(k)\, y(k-j) + e(k)

with interpolated coefficients ``a_j(k) = Σ_i Φ_i(k) a_{j,i}`` and exogenous part ``e(k)``.
A Python loop over ``k`` costs microseconds per sample; instead the record is cut into ``C``
chunks of ``L`` samples and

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

__all__ = ["solve_ltv_recursion", "solve_ltv_recursion_loop"]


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
        Chunk length ``L`` (default about ``√N``).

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
    length = max(order, chunk if chunk is not None else int(math.sqrt(count)) + 1)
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
