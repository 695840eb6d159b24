r"""Coulomb counting as the SoC baseline (eq. 2.32-2.33), with the current sensor's error.

.. math::
    \mathrm{SoC}(k) = \mathrm{SoC}(k-1) + \frac{t_k - t_{k-1}}{Q_c}\,\eta(I_m(k))\,I_m(k),
    \qquad I_m = g\,I + I_{off}

``I`` is the current the table holds (already a *measured* current in real and lab data); the
optional ``current_gain`` ``g`` and ``current_offset_A`` ``I_off`` add a further sensor error on
top of it, so the baseline's drift can be studied on clean data (the 1 % offset experiment).
The step uses the actual time increments of the table: dropped samples integrate over the
longer step, repeated samples (zero step) add nothing. Current positive charges the cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from nrmm.battery.models.features import DEFAULT_COULOMBIC_EFFICIENCY

__all__ = ["CoulombCounter", "coulomb_soc"]


def coulomb_soc(
    time_s: np.ndarray,
    current_A: np.ndarray,
    capacity_Ah: float,
    soc_init: float,
    current_offset_A: float = 0.0,
    current_gain: float = 1.0,
    coulombic_efficiency: float = DEFAULT_COULOMBIC_EFFICIENCY,
) -> np.ndarray:
    """Coulomb-counted SoC for every sample (eq. 2.33); ``SoC(0) = soc_init``.

    Non-finite currents count as zero (the sample adds no charge); raises ValueError on a
    non-increasing time axis or a bad capacity.
    """
    t = np.asarray(time_s, float)
    i = np.asarray(current_A, float)
    if t.ndim != 1 or t.shape != i.shape or t.size == 0:
        raise ValueError(
            f"time_s, current_A: expected equal non-empty 1-D arrays, got {t.shape}, {i.shape}"
        )
    if not capacity_Ah > 0.0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    if not np.isfinite(soc_init):
        raise ValueError(f"soc_init: expected a finite SoC, got {soc_init}")
    if not 0.0 < coulombic_efficiency <= 1.0:
        raise ValueError(f"coulombic_efficiency: expected 0 < η <= 1, got {coulombic_efficiency}")
    steps = np.diff(t, prepend=t[0])
    if not np.isfinite(steps).all() or np.any(steps < 0.0):
        raise ValueError("time_s: expected a finite, non-decreasing time axis")
    measured = current_gain * np.where(np.isfinite(i), i, 0.0) + current_offset_A
    eta = np.where(measured > 0.0, coulombic_efficiency, 1.0)  # eq. 4.19
    increments = steps / (3600.0 * capacity_Ah) * eta * measured  # eq. 2.33
    return float(soc_init) + np.cumsum(increments)


@dataclass(frozen=True)
class CoulombCounter:
    """The baseline estimator: ``estimate(table, soc_init)`` -> SoC per sample."""

    capacity_Ah: float
    current_offset_A: float = 0.0
    current_gain: float = 1.0
    coulombic_efficiency: float = DEFAULT_COULOMBIC_EFFICIENCY

    def __post_init__(self) -> None:
        if not self.capacity_Ah > 0.0:
            raise ValueError(f"capacity_Ah: expected a positive capacity, got {self.capacity_Ah}")
        if not np.isfinite(self.current_offset_A) or not self.current_gain > 0.0:
            raise ValueError(
                "current_offset_A, current_gain: expected a finite offset and a positive gain, "
                f"got {self.current_offset_A}, {self.current_gain}"
            )

    def estimate(self, table: pd.DataFrame, soc_init: float) -> np.ndarray:
        """SoC for every row of ``table`` (columns ``time_s, current_A``)."""
        missing = [c for c in ("time_s", "current_A") if c not in table.columns]
        if missing:
            raise ValueError(f"expected column(s) {missing}; the table has {list(table.columns)}")
        return coulomb_soc(
            table["time_s"].to_numpy(float),
            table["current_A"].to_numpy(float),
            self.capacity_Ah,
            soc_init,
            self.current_offset_A,
            self.current_gain,
            self.coulombic_efficiency,
        )
