r"""Normalised Gaussian validity functions of axis-orthogonal partitions (eq. 2.4-2.6).

A partition ``i`` is a hyperrectangle ``[lower_ij, upper_ij]`` of the normalised (0..1)
partition space; its centre is ``c_ij = (lower_ij + upper_ij)/2`` and its spread
``Δ_ij = upper_ij - lower_ij``.

.. math::
    \mu_i(\mathbf z) = \exp\Big(-\tfrac12 \sum_j \frac{(z_j - c_{ij})^2}{\sigma_{ij}^2}\Big),
    \quad \sigma_{ij} = k_{\sigma,j}\,\Delta_{ij},
    \quad \Phi_i = \frac{\mu_i}{\sum_l \mu_l}

Where every ``μ_i`` of a sample underflows (sharp ``k_σ`` far from every centre), the
log-memberships of that sample are shifted by their maximum before the normalisation, so the
validities always sum to 1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["centers_and_sigmas", "log_memberships", "memberships", "validity"]


def centers_and_sigmas(
    lower: np.ndarray, upper: np.ndarray, k_sigma: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c`` and standard deviations ``σ = k_σ Δ`` (eq. 2.6) of the partitions, (M, φ)."""
    lower = np.atleast_2d(np.asarray(lower, float))
    upper = np.atleast_2d(np.asarray(upper, float))
    k_sigma = np.asarray(k_sigma, float)
    if lower.shape != upper.shape or k_sigma.shape != (lower.shape[1],):
        raise ValueError(
            f"expected lower/upper of equal shape (M, φ) and k_sigma of shape (φ,), got "
            f"{lower.shape}, {upper.shape}, {k_sigma.shape}"
        )
    spread = upper - lower
    if np.any(spread <= 0.0) or np.any(k_sigma <= 0.0):
        raise ValueError("expected partitions of positive extent and k_sigma > 0")
    return 0.5 * (lower + upper), k_sigma[None, :] * spread  # eq. 2.6


def log_memberships(z: np.ndarray, centers: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """``log μ_i(z(k))`` of eq. 2.5 for every sample and partition, shape (N, M).

    The squared distances are expanded into one matrix product,
    ``-½ Σ_j w_ij (z_j - c_ij)² = [z², z, 1] · [-½ w, c w, -½ Σ_j c² w]ᵀ`` with ``w = 1/σ²``.
    """
    z = np.asarray(z, float)
    if z.ndim != 2 or z.shape[1] != centers.shape[1]:
        raise ValueError(
            f"z: expected shape (N, {centers.shape[1]}) in the partition space, got {z.shape}"
        )
    w = 1.0 / sigmas**2
    features = np.hstack([z * z, z, np.ones((z.shape[0], 1))])
    weights = np.hstack([-0.5 * w, centers * w, -0.5 * np.sum(centers**2 * w, axis=1)[:, None]])
    return np.minimum(features @ weights.T, 0.0)  # eq. 2.5 (≤ 0 up to rounding)


def memberships(
    z: np.ndarray, lower: np.ndarray, upper: np.ndarray, k_sigma: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised memberships ``μ`` (N, M), each row scaled by a positive factor, and their
    row sums, so that ``Φ = μ / sum`` (eq. 2.4).

    Rows are exponentiated directly; only rows whose memberships all underflow are shifted by
    their maximum log-membership first (exact, and rare: far outside every partition).
    """
    centers, sigmas = centers_and_sigmas(lower, upper, k_sigma)
    log_mu = log_memberships(z, centers, sigmas)
    mu = np.exp(log_mu)
    total = mu.sum(axis=1)
    small = np.flatnonzero(total < 1e-200)
    if small.size:
        shifted = np.exp(log_mu[small] - log_mu[small].max(axis=1, keepdims=True))
        mu[small] = shifted
        total[small] = shifted.sum(axis=1)
    return mu, total


def validity(
    z: np.ndarray, lower: np.ndarray, upper: np.ndarray, k_sigma: np.ndarray
) -> np.ndarray:
    """Normalised validities ``Φ_i(k)`` (eq. 2.4), shape (N, M); every row sums to 1."""
    mu, total = memberships(z, lower, upper, k_sigma)
    return mu / total[:, None]  # eq. 2.4
