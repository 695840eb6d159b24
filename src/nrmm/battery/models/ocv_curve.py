"""OCV curve files: a measured open-circuit voltage against SoC, as a structure's
``ocv_curve`` (:data:`~nrmm.battery.models.features.OCV_COLUMN` in Q).

A CSV with the columns ``soc`` (fraction, strictly increasing) and ``ocv_V``; lines starting
with ``#`` are comments (the provenance). The package ships the Panasonic 18650PF curve of the
``panasonic18650pf`` preset (:data:`PANASONIC_OCV_CURVE_FILE`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["PANASONIC_OCV_CURVE_FILE", "read_ocv_curve", "write_ocv_curve"]

PANASONIC_OCV_CURVE_FILE = (
    Path(__file__).resolve().parents[2] / "data" / "cells" / "panasonic18650pf_c20_ocv.csv"
)

Curve = tuple[tuple[float, ...], tuple[float, ...]]


def read_ocv_curve(path: str | Path) -> Curve:
    """``(soc points, volts)`` of an OCV curve file; a malformed file raises ValueError naming
    the file and what is wrong."""
    path = Path(path)
    try:
        table = pd.read_csv(path, comment="#")
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise ValueError(f"{path}: cannot read an OCV curve ({err})") from None
    missing = [c for c in ("soc", "ocv_V") if c not in table.columns]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {missing} of an OCV curve (found {list(table.columns)})"
        )
    soc = pd.to_numeric(table["soc"], errors="coerce").to_numpy(float)
    volts = pd.to_numeric(table["ocv_V"], errors="coerce").to_numpy(float)
    if soc.size < 2 or not np.all(np.isfinite(soc)) or not np.all(np.isfinite(volts)):
        raise ValueError(f"{path}: expected at least two rows of numbers in soc and ocv_V")
    if not np.all(np.diff(soc) > 0.0):
        raise ValueError(f"{path}: soc: expected strictly increasing values")
    return tuple(soc.tolist()), tuple(volts.tolist())


def write_ocv_curve(path: str | Path, curve: Curve, source: str) -> None:
    """Write ``curve`` with ``source`` (where it was measured, how) as its comment line."""
    lines = [f"# {' '.join(source.split())}", "soc,ocv_V"]
    lines += [f"{s:.4f},{v:.5f}" for s, v in zip(*curve, strict=True)]
    Path(path).write_text("\n".join(lines) + "\n")
