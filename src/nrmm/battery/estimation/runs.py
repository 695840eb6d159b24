"""Running a SoC estimator over contiguous records, and its error against a reference SoC.

A raw file becomes contiguous uniform records (:func:`nrmm.battery.models.cell.prepare_records`);
the estimator runs on each record in turn and carries its SoC across a gap by coulomb counting
the gap (its dynamic states restart from the measured voltage). Errors are reported after
convergence: the first time from which the estimate stays within ``band`` of the reference
(Fig. 3.21/3.23: 2 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.estimation.coulomb import CoulombCounter

__all__ = ["ENTRY_LIMIT_S", "METHODS", "estimate_records", "make_estimator", "soc_errors"]

METHODS = ("fuzzy", "ekf", "coulomb")
ENTRY_LIMIT_S = 300.0  # the estimate must first enter the band within this time


def make_estimator(model: Any, method: str, **options: Any) -> Any:
    """The estimator of ``method`` for a loaded model (``fuzzy``: LMN, ``ekf``: ecm2rc)."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    kind = getattr(model, "kind", None)
    if method == "fuzzy":
        if kind != "lmn":
            raise ValueError(f"method fuzzy: expected an LMN model file, got kind {kind!r}")
        from nrmm.battery.estimation.fuzzy import FuzzySocObserver

        return FuzzySocObserver(model, **options)
    if method == "ekf":
        if kind != "ecm2rc":
            raise ValueError(f"method ekf: expected an ecm2rc model file, got kind {kind!r}")
        from nrmm.battery.estimation.ekf import EkfSocEstimator

        return EkfSocEstimator(model, **options)
    return CoulombCounter(model.capacity_Ah_, **options)


def estimate_records(
    estimator: Any, records: Sequence[pd.DataFrame], soc_init: float
) -> pd.DataFrame:
    """Estimate over the records in order; one row per sample with ``record`` and, where the
    records carry it, the reference ``soc_reference``."""
    frames, soc = [], float(soc_init)
    previous_end: pd.DataFrame | None = None
    for n, record in enumerate(records):
        if previous_end is not None and "soc" in record.columns and "soc" in previous_end:
            soc += float(record["soc"].iloc[0]) - float(previous_end["soc"].iloc[-1])
        result = estimator.estimate(record, soc).to_frame()
        result["record"] = n
        if "soc" in record.columns:
            result["soc_reference"] = record["soc"].to_numpy(float)
        frames.append(result)
        soc = float(result["soc_internal"].iloc[-1])
        previous_end = record
    if not frames:
        raise ValueError("expected at least one record, got none")
    return pd.concat(frames, ignore_index=True)


def soc_errors(frame: pd.DataFrame, band: float = 0.02, column: str = "soc") -> dict[str, Any]:
    """RMSE and max error: whole run; after convergence (entering ``band`` to stay); after the
    first entry into ``band`` (``rmse_after_entry``, the one metric the SoC results use, with
    ``first_entry_time_s``; ``entered_in_time``: within :data:`ENTRY_LIMIT_S`). ``column``:
    ``soc`` (the bounded output) or ``soc_internal`` (the observer's state: what a start
    outside [0, 1] has to converge from)."""
    if "soc_reference" not in frame.columns:
        raise ValueError("soc_errors: expected a 'soc_reference' column (a reference SoC)")
    if column not in ("soc", "soc_internal"):
        raise ValueError(f"column: expected 'soc' or 'soc_internal', got {column!r}")
    err = frame[column].to_numpy(float) - frame["soc_reference"].to_numpy(float)
    t = frame["time_s"].to_numpy(float)
    outside = np.flatnonzero(np.abs(err) > band)
    if outside.size == 0:
        start = 0
    elif outside[-1] + 1 < err.size:
        start = int(outside[-1]) + 1
    else:
        start = None
    after = err[start:] if start is not None else np.array([])
    inside = np.flatnonzero(np.abs(err) <= band)
    entry = int(inside[0]) if inside.size else None
    after_entry = err[entry:] if entry is not None else np.array([])
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "max_abs": float(np.abs(err).max()),
        "converged": start is not None,
        "convergence_time_s": None if start is None else float(t[start] - t[0]),
        "rmse_after_convergence": float(np.sqrt(np.mean(after**2))) if after.size else None,
        "max_abs_after_convergence": float(np.abs(after).max()) if after.size else None,
        "first_entry_time_s": None if entry is None else float(t[entry] - t[0]),
        "rmse_after_entry": float(np.sqrt(np.mean(after_entry**2))) if after_entry.size else None,
        "max_abs_after_entry": float(np.abs(after_entry).max()) if after_entry.size else None,
        "entered_in_time": entry is not None and float(t[entry] - t[0]) <= ENTRY_LIMIT_S,
        "final_error": float(err[-1]),
        "band": band,
        "column": column,
        "n_flagged": int(np.count_nonzero(frame["flags"].to_numpy() & ~1)),
    }
