"""Normalised cross-correlation of a part with a signal, for all lags at once (eq. 4.79).

R_xy(l) = σ(l) Σ_k (x(k) − x̄) y(k − l) with a σ per lag, the Pearson correlation of x with each
window of y: bounded to [−1, 1], 1 only for an identical shape whatever the window's level. The
sums over k come from a FFT (``scipy.signal.correlate`` for one part, one ``scipy.fft`` transform
of y shared by several parts); the window sums of y and y² for σ(l) from cumulative sums, O(n)
for all lags (no library function gives the per-lag normalisation, so it is written here).
"""

from __future__ import annotations

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.signal import correlate

__all__ = ["correlations_of_parts", "normalised_cross_correlation"]


def normalised_cross_correlation(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R_xy(l) of eq. 4.79 with a per-lag σ (Pearson), l = samples back from the end of ``y``.

    ``R[l]`` compares ``x`` (length m) with ``y[n − m − l : n − l]``; ``R[0]`` is the end of y.
    Windows (or a template) with no variation give 0.
    """
    y = np.asarray(y, float)
    x = np.asarray(x, float)
    m, n = x.size, y.size
    if not 2 <= m <= n:
        raise ValueError(f"x, y: expected 2 <= len(x) <= len(y), got {m}, {n}")
    xc = x - x.mean()
    yc = y - y.mean()  # for the numerics of the cumulative sums only: R is shift invariant
    numerator = correlate(yc, xc, mode="valid")  # eq. 4.79: Σ_k x(k) y(k − l), all lags at once
    return _normalise(numerator, xc, *_cumulative_sums(yc))


def _cumulative_sums(yc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate(([0.0], np.cumsum(yc))), np.concatenate(([0.0], np.cumsum(yc * yc)))


def _normalise(numerator: np.ndarray, xc: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """σ(l) of eq. 4.79 per window from the cumulative sums of y; result ordered by lag."""
    m = xc.size
    s1 = c1[m:] - c1[:-m]
    ss_y = np.maximum(c2[m:] - c2[:-m] - s1 * s1 / m, 0.0)  # Σ (y − ȳ_l)² per window
    ss_x = float(xc @ xc)
    scale = ss_x * ss_y
    floor = 1e-12 * max(ss_x * float(np.max(ss_y, initial=0.0)), 1e-300)
    r = np.zeros(numerator.size)
    ok = scale > floor
    r[ok] = numerator[ok] / np.sqrt(scale[ok])  # eq. 4.79: σ(l) = 1/sqrt(Σx̃² Σỹ²)
    return r[::-1]


def correlations_of_parts(y: np.ndarray, lengths: list[int]) -> list[np.ndarray]:
    """R_xy,i of the parts ``y[-m:]`` for all ``lengths``; one FFT of y shared by all parts,
    the parts transformed together (one call per direction, the same numbers as one by one)."""
    yc = y - y.mean()
    n = yc.size
    n_fft = next_fast_len(n + max(lengths) - 1, real=True)
    spectrum = rfft(yc, n_fft)
    c1, c2 = _cumulative_sums(yc)
    parts = np.zeros((len(lengths), n_fft))  # each part centred, zero-padded
    for row, m in zip(parts, lengths, strict=True):
        row[:m] = yc[-m:] - yc[-m:].mean()
    full = irfft(spectrum * np.conj(rfft(parts, axis=1)), n_fft, axis=1)
    return [
        _normalise(full[i, : n - m + 1], parts[i, :m], c1, c2)  # eq. 4.79, lags 0 .. n − m
        for i, m in enumerate(lengths)
    ]
