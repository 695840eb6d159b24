"""Sampling of a measurement table: its rate, its gaps, and the lag of the voltage response."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

__all__ = ["estimate_response_lag", "sampling_summary", "split_at_gaps", "trim_rests"]


def sampling_summary(table: pd.DataFrame) -> dict[str, float]:
    """Median, minimum and maximum sampling interval in s, and whether sampling is uniform.

    Uniform means every interval lies within 1 % of the median.
    """
    dt = np.diff(table["time_s"].to_numpy(float))
    median = float(np.median(dt))
    return {
        "dt_median_s": median,
        "dt_min_s": float(dt.min()),
        "dt_max_s": float(dt.max()),
        "uniform": bool(np.all(np.abs(dt - median) <= 0.01 * median)),
    }


def split_at_gaps(table: pd.DataFrame, max_gap_s: float) -> list[pd.DataFrame]:
    """Split ``table`` into contiguous records wherever the time step exceeds ``max_gap_s``."""
    if not max_gap_s > 0.0:
        raise ValueError(f"max_gap_s: expected a positive interval, got {max_gap_s}")
    dt = np.diff(table["time_s"].to_numpy(float))
    cuts = np.flatnonzero(dt > max_gap_s) + 1
    bounds = [0, *cuts.tolist(), len(table)]
    parts = []
    for start, stop in itertools.pairwise(bounds):
        part = table.iloc[start:stop].reset_index(drop=True)
        part.attrs = dict(table.attrs)
        parts.append(part)
    return parts


def trim_rests(
    record: pd.DataFrame,
    keep_after_s: float = 300.0,
    keep_before_s: float = 10.0,
    zero_current_A: float = 0.05,
) -> list[pd.DataFrame]:
    """A record whose long rests are shortened: pieces around each load, in time order.

    A pulse test (HPPC) is mostly rest: 10 s pulses between 20 min rests. The rest's
    information is its relaxation (the first minutes) and the rested voltage at its end. Every
    rest longer than ``keep_after_s + keep_before_s`` keeps its first ``keep_after_s`` (the end
    of one piece) and its last ``keep_before_s`` (the start of the next). The piece that starts
    late in a rest starts rested, so a model restarted there carries no dynamic state across
    the cut. Each piece keeps the record's columns (its ``soc`` continues) and ``attrs``.
    """
    if not keep_after_s > 0.0 or not keep_before_s > 0.0:
        raise ValueError(
            f"keep_after_s, keep_before_s: expected positive durations, got "
            f"{keep_after_s}, {keep_before_s}"
        )
    t = record["time_s"].to_numpy(float)
    rest = np.abs(record["current_A"].to_numpy(float)) <= zero_current_A
    edges = np.flatnonzero(np.diff(rest.astype(np.int8))) + 1
    bounds = [0, *edges.tolist(), len(record)]
    keep = np.ones(len(record), dtype=bool)
    for start, stop in itertools.pairwise(bounds):
        if not rest[start] or t[stop - 1] - t[start] <= keep_after_s + keep_before_s:
            continue
        keep[(t > t[start] + keep_after_s) & (t < t[stop - 1] - keep_before_s)] = False
    runs = np.flatnonzero(np.diff(np.concatenate(([0], keep.astype(np.int8), [0]))))
    pieces = []
    for start, stop in zip(runs[::2], runs[1::2], strict=True):
        piece = record.iloc[start:stop].reset_index(drop=True)
        piece.attrs = dict(record.attrs)
        pieces.append(piece)
    return pieces


def estimate_response_lag(table: pd.DataFrame, max_lag: int = 10) -> int:
    """Samples by which the voltage follows the current (the ohmic step's peak lag).

    The cross-correlation of the current and voltage increments peaks where the voltage
    step answers the current step; a negative result would mean the voltage leads.
    """
    di = np.diff(table["current_A"].to_numpy(float))
    dv = np.diff(table["voltage_V"].to_numpy(float))
    if np.allclose(di, 0.0):
        raise ValueError("estimate_response_lag: the current never changes, no lag to estimate")
    lags = np.arange(-max_lag, max_lag + 1)
    scores = [_shifted_dot(di, dv, int(k)) for k in lags]
    return int(lags[int(np.argmax(scores))])


def _shifted_dot(a: np.ndarray, b: np.ndarray, k: int) -> float:
    """sum_j a[j] * b[j + k] over the overlap."""
    n = len(a)
    if k >= 0:
        return float(np.dot(a[: n - k], b[k:]))
    return float(np.dot(a[-k:], b[: n + k]))
