r"""Normalised Gaussian validity functions of axis-orthogonal partitions (eq. 2.4-2.6).

A partition ``i`` is a hyperrectangle ``[lower_ij, upper_ij]`` of the normalised (0..1)
partition space; its centre is ``c_ij = (lower_ij + upper_ij)/2`` and its spread
``Δ_ij = upper_ij - lower_ij``.

.. math::
    \mu_i(\mathbf z) = \exp\Big(-\tfrac12 \sum_j \frac{(z_j - c_{ij})^2}{\sigma_{ij}^2}\Big),
    \quad \sigma_{ij} = k_{\sigma,j}\,\Delta_{ij},
    \quad \Phi_i = \frac{\mu_i}{\sum_l \mu_l}

The normalisation is computed from the log-memberships shifted by their row maximum, so it is
exact where every ``μ_i`` underflows (sharp ``k_σ`` far from every centre): the validities
always sum to 1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["centers_and_sigmas", "log_memberships", "validity"]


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

    The squared distances are expanded into two small matrix products,
    ``Σ_j w_ij (z_j - c_ij)² = z² wᵀ - 2 z (c w)ᵀ + Σ_j c_ij² w_ij`` with ``w = 1/σ²``.
    """
    z = np.asarray(z, float)
    if z.ndim != 2 or z.shape[1] != centers.shape[1]:
        raise ValueError(
            f"z: expected shape (N, {centers.shape[1]}) in the partition space, got {z.shape}"
        )
    w = 1.0 / sigmas**2
    quad = (z * z) @ w.T - 2.0 * z @ (centers * w).T + np.sum(centers**2 * w, axis=1)[None, :]
    return -0.5 * np.maximum(quad, 0.0)  # eq. 2.5


def validity(
    z: np.ndarray, lower: np.ndarray, upper: np.ndarray, k_sigma: np.ndarray
) -> np.ndarray:
    """Normalised validities ``Φ_i(k)`` (eq. 2.4), shape (N, M); every row sums to 1."""
    centers, sigmas = centers_and_sigmas(lower, upper, k_sigma)
    log_mu = log_memberships(z, centers, sigmas)
    log_mu -= log_mu.max(axis=1, keepdims=True)
    mu = np.exp(log_mu)
    return mu / mu.sum(axis=1, keepdims=True)  # eq. 2.4
