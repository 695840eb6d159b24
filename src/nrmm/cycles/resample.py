"""Explicit resampling of a logged duty cycle onto the 10 ms grid of the closed loop.

A machine's logger rarely writes at 100 Hz. Nothing resamples implicitly (a duty cycle at
another rate is refused by :func:`~nrmm.cycles.schema.validate_duty_cycle`); this function does
it on request:

* ``load_power_W`` is resampled **energy-conserving**: the logged power is taken as held over
  the interval that ends at each sample (zero-order hold, as a logger averages), and the new
  value at ``t_k`` is the mean power over ``(t_k − dt_s, t_k]``, from the cumulative energy;
  the load energy of the result equals the log's over the common span;
* ``accelerator`` and ``driving_speed_m_s`` are interpolated linearly;
* the labels ``cycle_type`` and ``cycle_index`` are held from the last logged sample.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from nrmm.cycles.schema import DEFAULT_DT_S, LABEL_COLUMNS, OPTIONAL_COLUMNS, validate_duty_cycle
from nrmm.signals.resample import interval_mean

__all__ = ["resample_duty_cycle"]


def resample_duty_cycle(
    table: pd.DataFrame,
    dt_s: float = DEFAULT_DT_S,
    source: str = "duty cycle",
    max_gap_s: float = 10.0,
) -> pd.DataFrame:
    """``table`` (any sampling, strictly increasing ``time_s``) on a uniform ``dt_s`` grid.

    The grid starts at 0 s (the log's first sample); a logged interval longer than
    ``max_gap_s`` is refused, naming the row: interpolating across a pause invents a load.
    """
    if not (np.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s: expected a positive interval in s, got {dt_s}")
    if not (np.isfinite(max_gap_s) and max_gap_s > 0.0):
        raise ValueError(f"max_gap_s: expected a positive duration in s, got {max_gap_s}")
    for column in ("time_s", "load_power_W"):
        if column not in table.columns:
            raise ValueError(
                f"{source}: missing column {column!r}; the table has {list(table.columns)}"
            )
    t = table["time_s"].to_numpy(float)
    p = table["load_power_W"].to_numpy(float)
    if t.size < 2 or not np.isfinite(t).all() or np.any(np.diff(t) <= 0.0):
        bad = int(np.argmax(np.diff(t) <= 0.0)) + 1 if t.size >= 2 else 0
        raise ValueError(
            f"{source}: column 'time_s' row {bad}: expected at least two strictly increasing, "
            "finite time stamps"
        )
    steps = np.diff(t)
    if steps.max() > max_gap_s:
        k = int(np.argmax(steps)) + 1
        raise ValueError(
            f"{source}: column 'time_s' row {k}: a gap of {steps[k - 1]:g} s exceeds "
            f"max_gap_s = {max_gap_s:g} s; cut the log at its pauses first"
        )
    n = int(np.floor((t[-1] - t[0]) / dt_s + 1e-9)) + 1
    grid = t[0] + dt_s * np.arange(n)
    out = pd.DataFrame({"time_s": grid - t[0]})
    out["load_power_W"] = interval_mean(t, p, grid, dt_s)
    for column in OPTIONAL_COLUMNS:
        if column in table.columns:
            out[column] = np.interp(grid, t, table[column].to_numpy(float))
    for column in LABEL_COLUMNS:
        if column in table.columns:
            index = np.searchsorted(t, grid, side="right") - 1
            out[column] = table[column].to_numpy()[np.clip(index, 0, t.size - 1)]
    out["time_s"] = np.round(out["time_s"].to_numpy(), 9)
    return validate_duty_cycle(out, source=f"{source} (resampled)", dt_s=dt_s)
