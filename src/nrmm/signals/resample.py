"""Explicit resampling and segment selection of measurement tables.

Nothing in nrmm resamples implicitly: a model refuses data at another rate and the user calls
:func:`resample_uniform`. Current is resampled charge-conserving (the mean over each new
interval, from the cumulative charge), so coulomb counting on the result gives the same charge;
voltage, temperatures and SoC are interpolated linearly at the new time stamps.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from nrmm.signals.schema import validate_measurement

__all__ = ["interval_mean", "resample_uniform", "select_segment"]


def resample_uniform(
    table: pd.DataFrame, dt_s: float, max_gap_s: float | None = None
) -> pd.DataFrame:
    """Resample ``table`` onto a uniform grid with step ``dt_s`` starting at its first sample.

    The current in the logged table is taken as held over the interval that ends at each sample
    (zero-order hold, as a tester logs it); the new current at ``t_k`` is the mean current over
    ``(t_k - dt_s, t_k]``.

    Parameters
    ----------
    table
        A valid measurement table.
    dt_s
        New sampling interval in s.
    max_gap_s
        If given, refuse tables with an interval longer than this (split them first with
        :func:`nrmm.signals.timing.split_at_gaps`): interpolating across a long pause invents data.
    """
    validate_measurement(table, source=str(table.attrs.get("source", "<table>")))
    if not dt_s > 0.0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
    t = table["time_s"].to_numpy(float)
    if max_gap_s is not None and np.max(np.diff(t)) > max_gap_s:
        k = int(np.argmax(np.diff(t))) + 1
        raise ValueError(
            f"resample_uniform: time step {t[k] - t[k - 1]:g} s at row {k} exceeds "
            f"max_gap_s={max_gap_s:g}; split the table at its gaps first"
        )
    n = int(np.floor((t[-1] - t[0]) / dt_s + 1e-9)) + 1
    grid = t[0] + dt_s * np.arange(n)
    out = pd.DataFrame({"time_s": grid})
    out["current_A"] = interval_mean(t, table["current_A"].to_numpy(float), grid, dt_s)
    for column in table.columns:
        if column not in ("time_s", "current_A"):
            out[column] = np.interp(grid, t, table[column].to_numpy(float))
    out.attrs = dict(table.attrs)
    out.attrs["dt_s"] = float(dt_s)
    return out


def select_segment(
    table: pd.DataFrame, start_s: float | None = None, stop_s: float | None = None
) -> pd.DataFrame:
    """Rows with ``start_s <= time_s < stop_s`` (open ends where ``None``), index reset."""
    t = table["time_s"].to_numpy(float)
    keep = np.ones(len(t), dtype=bool)
    if start_s is not None:
        keep &= t >= start_s
    if stop_s is not None:
        keep &= t < stop_s
    if keep.sum() < 2:
        raise ValueError(
            f"select_segment: fewer than 2 samples in [{start_s}, {stop_s}) "
            f"(table spans {t[0]:g}..{t[-1]:g} s)"
        )
    part = table.loc[keep].reset_index(drop=True)
    part.attrs = dict(table.attrs)
    return part


def interval_mean(t: np.ndarray, x: np.ndarray, grid: np.ndarray, dt_s: float) -> np.ndarray:
    """Mean of a zero-order-held signal over ``(g − dt_s, g]`` for every grid time ``g``.

    The value of sample k holds over ``(t[k-1], t[k]]`` (as a logger averages), so the
    integral of the result equals the log's: charge for a current, energy for a power. The first
    grid point (no full interval before it) takes the first sample.
    """
    integral = np.concatenate([[0.0], np.cumsum(x[1:] * np.diff(t))])
    at_grid = np.interp(grid, t, integral)
    before = np.interp(grid - dt_s, t, integral, left=np.nan)
    mean = (at_grid - before) / dt_s
    mean[0] = x[0]
    return np.where(np.isfinite(mean), mean, x[0])
