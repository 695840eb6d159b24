"""Pareto fronts of a study's rows: the runs no other run beats on every objective."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

__all__ = ["pareto_mask"]


def pareto_mask(table: pd.DataFrame, objectives: Sequence[str]) -> np.ndarray:
    """True for the non-dominated rows, all ``objectives`` minimised.

    Row a dominates row b when a is no worse on every objective and better on one. Rows with
    a non-finite objective are never on the front (and dominate nothing). O(N²) comparisons,
    fine for the thousands of rows of a study.
    """
    missing = [c for c in objectives if c not in table.columns]
    if missing:
        raise ValueError(f"objectives: no column(s) {missing}; the table has {list(table.columns)}")
    values = table[list(objectives)].to_numpy(float)
    finite = np.isfinite(values).all(axis=1)
    mask = finite.copy()
    pts = values[finite]
    idx = np.flatnonzero(finite)
    for k, p in zip(idx, pts, strict=True):
        no_worse = np.all(pts <= p, axis=1)
        better = np.any(pts < p, axis=1)
        if np.any(no_worse & better):
            mask[k] = False
    return mask
