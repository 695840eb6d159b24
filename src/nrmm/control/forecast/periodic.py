"""The continuation of a detected cycle, Z_CD = [z_cyc ... z_cyc] (section 4.4.2), between samples.

y_CD holds the load at the master's sampling time t_s,m (0.25 s), but a work cycle lasts no
whole number of samples, and a varied repetition of it not the same time as the one before.
Three pure functions place the forecast in time:

* :func:`refined_period`: the detected period refined between samples (the vertex of the
  parabola through the whole cycle's correlation at its best lag and the lags beside it; a
  whole-sample period would shift the forecast by up to half a sample per cycle of the horizon);
* :func:`phase_lag`: where in the last cycle *now* is, an extension: the lag, the period plus
  whole samples within its tolerance, at which the last few seconds of y_CD best match (least
  squares) the signal that much earlier. It follows a repetition that runs faster or slower
  than the one before, where "one period ago" is out of phase;
* :func:`periodic_forecast`: y_CD continued at fractional positions, the first cycle ahead read
  ``lag`` samples back, every further one a period back, linearly interpolated.

Three-point parabolic interpolation of a correlation peak is the usual sub-sample estimate of a
delay; it is written here because it is three lines.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from nrmm.control.forecast.correlation import normalised_cross_correlation

if TYPE_CHECKING:
    from nrmm.control.forecast.cycle_detection import CycleDetectionParameters

__all__ = ["periodic_forecast", "phase_lag", "refined_period"]


def _peak_offset(left: float, mid: float, right: float) -> float:
    """Offset (−0.5 .. 0.5) of the maximum of the parabola through three equidistant points;
    0 when the parabola has no maximum (not curved downwards)."""
    curvature = left - 2.0 * mid + right
    if not curvature < 0.0:
        return 0.0
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def refined_period(y_cd: np.ndarray, s_cyc: int, params: CycleDetectionParameters) -> float:
    """The period ``s_cyc`` (samples) refined between samples: the vertex of the parabola through
    the whole cycle's R at its best lag near ``s_cyc`` and the two lags beside it."""
    y = np.asarray(y_cd, float)
    tol = int(max(1.0, params.spacing_tolerance * s_cyc))
    if y.size < 2 * s_cyc + tol + 1:
        return float(s_cyc)
    r = normalised_cross_correlation(y[-(2 * s_cyc + tol + 1) :], y[-s_cyc:])
    lags = np.arange(max(s_cyc - tol, 1), min(s_cyc + tol, r.size - 2) + 1)
    best = int(lags[np.argmax(r[lags])])
    return best + _peak_offset(r[best - 1], r[best], r[best + 1])


def phase_lag(y_cd: np.ndarray, period: float, window: int, tolerance: float) -> float:
    """How many samples back the last cycle was where y_CD is now: ``period + d``.

    d is the whole number of samples within ``± max(1, tolerance · period)`` for which the
    window of ``window`` samples ending ``period + d`` samples back (linearly interpolated, as
    the forecast reads it) has the least squared difference to the last ``window`` samples.
    Whole-sample steps keep the period's own fraction: over a few seconds the error curve is not
    symmetric about its minimum, so a parabola through it would move an exact repetition off its
    period. ``period`` when y_CD is too short to search.
    """
    y = np.asarray(y_cd, float)
    tol = int(max(1.0, tolerance * period))
    base = int(np.floor(period))
    frac = period - base
    low, high = base - tol, base + tol + 1  # whole lags whose windows are blended
    if window < 2 or low < 1 or y.size < high + window:
        return float(period)
    # rows: windows ending high .. low samples back (oldest first)
    rows = sliding_window_view(y[y.size - window - high : y.size - low], window)[::-1]
    blended = (1.0 - frac) * rows[:-1] + frac * rows[1:]  # lag base + d, d = -tol .. tol
    errors = np.sum((blended - y[-window:]) ** 2, axis=1)
    return float(period + int(np.argmin(errors)) - tol)


def periodic_forecast(
    y_cd: np.ndarray,
    s_cyc: float,
    positions: np.ndarray,
    n_cycles: int = 1,
    lag: float | None = None,
) -> np.ndarray:
    """Z_CD: y_CD continued with period ``s_cyc`` (samples, not necessarily whole) at
    fractional sample ``positions``.

    Position ``n − 1`` is the last sample of y_CD (length n), ``n − 1 + j`` is j master samples
    later. Positions past the end are moved back by ``lag`` (default ``s_cyc``) and then by
    whole cycles into ``(n − 1 − s_cyc, n − 1]``, so ``Z_CD = [z_cyc ... z_cyc]`` with z_cyc the
    last s_cyc samples, then interpolated linearly. ``n_cycles > 1`` (an extension) averages
    z_cyc over the last ``n_cycles`` cycles (as far as y_CD reaches), which smooths the
    cycle-to-cycle variation of the phase timing.
    """
    y = np.asarray(y_cd, float)
    n = y.size
    first = s_cyc if lag is None else lag
    if not (1 <= s_cyc < n and 1 <= first < n):
        raise ValueError(
            f"s_cyc, lag: expected within [1, len(y_cd) = {n}), got {s_cyc!r}, {lag!r}"
        )
    if n_cycles < 1:
        raise ValueError(f"n_cycles: expected >= 1, got {n_cycles!r}")
    pos = np.asarray(positions, float)
    q = np.where(pos > n - 1, pos - first, pos)  # the first cycle ahead: ``lag`` back
    k = np.maximum(np.ceil((q - (n - 1)) / s_cyc - 1e-9), 0.0)
    q = q - k * s_cyc  # every further one a period back: Z_CD = [z_cyc ... z_cyc]
    n_avg = max(1, min(n_cycles, int((n - 1) // s_cyc)))
    total = np.zeros(q.shape)
    for j in range(n_avg):
        qj = q - j * s_cyc
        i = np.clip(np.floor(qj).astype(np.int64), 0, n - 2)
        frac = qj - i
        total += (1.0 - frac) * y[i] + frac * y[i + 1]
    return total / n_avg
