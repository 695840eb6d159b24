"""The SoC estimator protocol: what a BMS calls once per sample, and the batch run built on it.

An estimator is reset to a first guess, then stepped with each measured sample:

>>> from nrmm.battery.estimation.coulomb import CoulombCounter
>>> counter = CoulombCounter(capacity_Ah=2.0, coulombic_efficiency=1.0)
>>> counter.reset(0.5)
>>> est = counter.step(current_A=-2.0, voltage_V=3.6, temperature_degC=25.0, dt_s=360.0)
>>> round(est.soc, 3)  # 2 A for 0.1 h out of 2 Ah
0.4

Current is positive when it charges the cell; ``dt_s`` is the time since the previous sample
(0 on the first one, which only initialises the estimator's dynamic states). A step never
raises on bad measurements and never returns NaN: a missing voltage skips the correction, a
missing current counts no charge, a repeated sample (``dt_s = 0`` after the first) holds the
estimate, each flagged in :attr:`SocEstimate.flags`. The SoC handed out is bounded to [0, 1]; the
estimator's own state (``soc_internal``) may lie outside (a 200 % start has to converge from
there).

:func:`estimate_by_steps` runs any estimator over a measurement table; estimators with a faster
batch path (:class:`~nrmm.battery.estimation.fuzzy.FuzzySocObserver`) reproduce it sample for
sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd

__all__ = [
    "FLAG_CURRENT_MISSING",
    "FLAG_SOC_OUTSIDE",
    "FLAG_TIME_IRREGULAR",
    "FLAG_VOLTAGE_IMPLAUSIBLE",
    "SocEstimate",
    "SocEstimator",
    "SocTrajectory",
    "estimate_by_steps",
    "time_steps",
]

FLAG_SOC_OUTSIDE = 1  # the internal SoC estimate lies outside [0, 1]
FLAG_VOLTAGE_IMPLAUSIBLE = 2  # voltage missing or far outside the model's range: no correction
FLAG_CURRENT_MISSING = 4  # current missing: no charge counted for the sample
FLAG_TIME_IRREGULAR = 8  # repeated sample skipped, or a dropped sample bridged

MEASUREMENT_COLUMNS = ("time_s", "current_A", "voltage_V", "temperature_degC")


@dataclass(frozen=True)
class SocEstimate:
    """One step's estimate.

    Attributes
    ----------
    soc : float
        State of charge bounded to [0, 1] (fraction): what a consumer gets.
    soc_sd : float
        Standard deviation of the SoC estimate (fraction) from the estimator's covariance; for
        coulomb counting the growth of the current sensor's uncertainty.
    soc_internal : float
        The estimator's own SoC state (may lie outside [0, 1]).
    voltage_hat_V : float
        The model's a-priori terminal voltage for this sample, V (NaN when it has none).
    flags : int
        Bit field of the ``FLAG_*`` constants.
    """

    soc: float
    soc_sd: float
    soc_internal: float
    voltage_hat_V: float
    flags: int


@dataclass(frozen=True)
class SocTrajectory:
    """An estimation run: one entry per input row (arrays of the :class:`SocEstimate` fields)."""

    time_s: np.ndarray
    soc: np.ndarray
    soc_internal: np.ndarray
    voltage_hat_V: np.ndarray
    flags: np.ndarray
    soc_sd: np.ndarray | None = None

    def to_frame(self) -> pd.DataFrame:
        frame = pd.DataFrame(
            {
                "time_s": self.time_s,
                "soc": self.soc,
                "soc_internal": self.soc_internal,
                "voltage_hat_V": self.voltage_hat_V,
                "flags": self.flags,
            }
        )
        if self.soc_sd is not None:
            frame["soc_sd"] = self.soc_sd
        return frame


@runtime_checkable
class SocEstimator(Protocol):
    """What a BMS runs: ``reset`` once, ``step`` per sample; ``estimate`` over a whole table."""

    def reset(self, soc0: float) -> None:
        """Start again from the SoC guess ``soc0`` (fraction; may lie outside [0, 1])."""
        ...

    def step(
        self, current_A: float, voltage_V: float, temperature_degC: float, dt_s: float
    ) -> SocEstimate:
        """Take one measured sample, ``dt_s`` after the previous one."""
        ...

    def estimate(self, table: pd.DataFrame, soc_init: float) -> SocTrajectory:
        """The estimate for every row of a measurement table, from ``soc_init``."""
        ...


def time_steps(time_s: np.ndarray) -> np.ndarray:
    """``dt_s`` of every row for :meth:`SocEstimator.step`: 0 for the first, then the increments.

    Raises ValueError on a time axis that is not finite or runs backwards.
    """
    t = np.asarray(time_s, float)
    steps = np.diff(t, prepend=t[:1])
    if not np.isfinite(steps).all() or np.any(steps < 0.0):
        raise ValueError("time_s: expected a finite, non-decreasing time axis")
    return steps


def check_table(table: pd.DataFrame, columns: tuple[str, ...] = MEASUREMENT_COLUMNS) -> None:
    """Raise ValueError naming the missing columns (and the ones the table has)."""
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"expected column(s) {missing}; the table has {list(table.columns)}")
    if len(table) == 0:
        raise ValueError("expected at least one row, got an empty table")


def estimate_by_steps(
    estimator: SocEstimator, table: pd.DataFrame, soc_init: float
) -> SocTrajectory:
    """Reset ``estimator`` to ``soc_init`` and step it through every row of ``table``."""
    check_table(table)
    if not np.isfinite(soc_init):
        raise ValueError(f"soc_init: expected a finite SoC, got {soc_init}")
    t = table["time_s"].to_numpy(float)
    dt = time_steps(t)
    i = table["current_A"].to_numpy(float)
    v = table["voltage_V"].to_numpy(float)
    temp = table["temperature_degC"].to_numpy(float)
    estimator.reset(float(soc_init))
    out = np.empty((t.size, 4))
    flags = np.empty(t.size, dtype=np.int64)
    for k in range(t.size):
        e = estimator.step(i[k], v[k], temp[k], dt[k])
        out[k] = (e.soc, e.soc_internal, e.voltage_hat_V, e.soc_sd)
        flags[k] = e.flags
    return SocTrajectory(
        time_s=t,
        soc=out[:, 0],
        soc_internal=out[:, 1],
        voltage_hat_V=out[:, 2],
        flags=flags,
        soc_sd=out[:, 3],
    )
