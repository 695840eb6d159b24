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

import math

import numpy as np
import pandas as pd

from nrmm.battery.estimation.base import (
    FLAG_CURRENT_MISSING,
    FLAG_SOC_OUTSIDE,
    FLAG_TIME_IRREGULAR,
    SocEstimate,
    SocTrajectory,
    check_table,
)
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


class CoulombCounter:
    """The baseline estimator (eq. 2.33) behind the
    :class:`~nrmm.battery.estimation.base.SocEstimator` protocol; it ignores voltage and
    temperature.

    ``soc_sd`` is the spread that an unknown current offset of standard deviation
    ``current_offset_sd_A`` has accumulated since the reset, on top of ``initial_soc_sd``:
    ``√(σ_0² + (σ_off · t / (3600 Q_c))²)`` (a drift that no correction ever bounds).
    """

    def __init__(
        self,
        capacity_Ah: float,
        current_offset_A: float = 0.0,
        current_gain: float = 1.0,
        coulombic_efficiency: float = DEFAULT_COULOMBIC_EFFICIENCY,
        initial_soc_sd: float = 0.0,
        current_offset_sd_A: float = 0.0,
    ) -> None:
        if not capacity_Ah > 0.0:
            raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
        if not math.isfinite(current_offset_A) or not current_gain > 0.0:
            raise ValueError(
                "current_offset_A, current_gain: expected a finite offset and a positive gain, "
                f"got {current_offset_A}, {current_gain}"
            )
        if not 0.0 < coulombic_efficiency <= 1.0:
            raise ValueError(
                f"coulombic_efficiency: expected 0 < η <= 1, got {coulombic_efficiency}"
            )
        if not (initial_soc_sd >= 0.0 and current_offset_sd_A >= 0.0):
            raise ValueError(
                "initial_soc_sd, current_offset_sd_A: expected values >= 0, got "
                f"{initial_soc_sd}, {current_offset_sd_A}"
            )
        self.capacity_Ah = float(capacity_Ah)
        self.current_offset_A = float(current_offset_A)
        self.current_gain = float(current_gain)
        self.coulombic_efficiency = float(coulombic_efficiency)
        self.initial_soc_sd = float(initial_soc_sd)
        self.current_offset_sd_A = float(current_offset_sd_A)
        self.reset(0.5)

    def reset(self, soc0: float) -> None:
        """Start counting from ``soc0``."""
        if not math.isfinite(soc0):
            raise ValueError(f"soc0: expected a finite SoC, got {soc0}")
        self.soc_ = float(soc0)
        self.elapsed_s_ = 0.0

    def step(
        self, current_A: float, voltage_V: float, temperature_degC: float, dt_s: float
    ) -> SocEstimate:
        """Count the charge of one sample (``dt_s`` × the sample's current)."""
        flags = 0
        if not math.isfinite(current_A):
            flags |= FLAG_CURRENT_MISSING
            current_A = 0.0
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            flags |= FLAG_TIME_IRREGULAR
            dt_s = 0.0
        measured = self.current_gain * current_A + self.current_offset_A
        eta = self.coulombic_efficiency if measured > 0.0 else 1.0  # eq. 4.19
        self.soc_ += dt_s / (3600.0 * self.capacity_Ah) * eta * measured  # eq. 2.33
        self.elapsed_s_ += dt_s
        drift = self.current_offset_sd_A * self.elapsed_s_ / (3600.0 * self.capacity_Ah)
        s = self.soc_
        if not 0.0 <= s <= 1.0:
            flags |= FLAG_SOC_OUTSIDE
        return SocEstimate(
            soc=min(max(s, 0.0), 1.0),
            soc_sd=math.hypot(self.initial_soc_sd, drift),
            soc_internal=s,
            voltage_hat_V=math.nan,
            flags=flags,
        )

    def estimate(self, table: pd.DataFrame, soc_init: float) -> SocTrajectory:
        """SoC for every row of ``table`` (columns ``time_s, current_A``), vectorised."""
        check_table(table, ("time_s", "current_A"))
        t = table["time_s"].to_numpy(float)
        i = table["current_A"].to_numpy(float)
        soc = coulomb_soc(
            t, i, self.capacity_Ah, soc_init, self.current_offset_A, self.current_gain,
            self.coulombic_efficiency,
        )  # fmt: skip
        flags = np.where(np.isfinite(i), 0, FLAG_CURRENT_MISSING)
        flags |= np.where((soc < 0.0) | (soc > 1.0), FLAG_SOC_OUTSIDE, 0)
        drift = self.current_offset_sd_A * (t - t[0]) / (3600.0 * self.capacity_Ah)
        self.soc_, self.elapsed_s_ = float(soc[-1]), float(t[-1] - t[0])
        return SocTrajectory(
            time_s=t,
            soc=np.clip(soc, 0.0, 1.0),
            soc_internal=soc,
            voltage_hat_V=np.full(soc.size, np.nan),
            flags=flags.astype(np.int64),
            soc_sd=np.hypot(self.initial_soc_sd, drift),
        )
