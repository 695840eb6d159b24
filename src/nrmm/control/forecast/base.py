"""Load forecasts for the master MPC: the disturbance trajectory Z_CD (section 4.3.5, 4.4.2).

The master MPC predicts the load power over a whole working cycle (N_p = 100 non-equidistant
instants, eq. 4.18). Where that trajectory comes from is a separate concept with one small
interface, :class:`LoadForecaster`:

- ``reset()`` forgets everything (a new run);
- ``update(time_s, load_power_W)`` is called every plant sample (0.01 s) with the measured load;
- ``forecast(offsets_s)`` returns the predicted ``P_load`` in W at the given future offsets in
  seconds from the last update (``offsets_s >= 0``).

Two forecasters live here: :class:`PersistenceForecaster` (the last measured value held over the
horizon, the "no knowledge" baseline) and :class:`KnownCycleForecaster` (the exact future of a
given duty-cycle table, the "perfect prediction" upper bound). The cycle detection of eq. 4.79-4.80
(``nrmm.control.forecast.cycle_detection.CycleDetector``) implements the same protocol.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd

__all__ = ["KnownCycleForecaster", "LoadForecaster", "PersistenceForecaster"]


@runtime_checkable
class LoadForecaster(Protocol):
    """Predicts the load power ``P_load`` (W, positive when the work consumes shaft power)."""

    def reset(self) -> None:
        """Forget all measurements (start of a run)."""
        ...

    def update(self, time_s: float, load_power_W: float) -> None:
        """Take the measured load of one plant sample (every 0.01 s)."""
        ...

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        """Predicted ``P_load`` in W at ``offsets_s`` seconds after the last update."""
        ...


def _check_offsets(offsets_s: np.ndarray) -> np.ndarray:
    t = np.asarray(offsets_s, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"offsets_s: expected a 1-D array, got shape {t.shape}")
    if t.size and (not np.all(np.isfinite(t)) or np.min(t) < 0.0):
        raise ValueError("offsets_s: expected finite offsets >= 0 s from now")
    return t


class PersistenceForecaster:
    """The last measured load, held over the whole horizon (0 W before the first update)."""

    def __init__(self) -> None:
        self._last_W = 0.0

    def reset(self) -> None:
        self._last_W = 0.0

    def update(self, time_s: float, load_power_W: float) -> None:
        self._last_W = float(load_power_W)

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        t = _check_offsets(offsets_s)
        return np.full(t.shape, self._last_W)


class KnownCycleForecaster:
    """The exact future of a known duty-cycle table (perfect prediction).

    Parameters
    ----------
    cycle : DataFrame
        Duty-cycle table with ``time_s`` and ``load_power_W`` (strictly increasing time).
    periodic : bool
        If True the table repeats after its end (a run of repeated cycles, period =
        duration + one sample); otherwise its last value is held.
    """

    def __init__(self, cycle: pd.DataFrame, periodic: bool = False) -> None:
        for col in ("time_s", "load_power_W"):
            if col not in cycle.columns:
                raise ValueError(f"cycle: missing column {col!r}, got {list(cycle.columns)}")
        t = cycle["time_s"].to_numpy(dtype=float)
        p = cycle["load_power_W"].to_numpy(dtype=float)
        if t.size < 2 or np.any(np.diff(t) <= 0.0):
            raise ValueError("cycle: expected at least 2 samples with strictly increasing time_s")
        self._t = t - t[0]
        self._p = p
        self._t0 = float(t[0])
        self._period_s = float(self._t[-1] + (t[1] - t[0]))
        self.periodic = periodic
        self._now_s = self._t0

    def reset(self) -> None:
        self._now_s = self._t0

    def update(self, time_s: float, load_power_W: float) -> None:
        self._now_s = float(time_s)

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        t = _check_offsets(offsets_s) + (self._now_s - self._t0)
        if self.periodic:
            t = np.mod(t, self._period_s)
        return np.interp(t, self._t, self._p)
