"""The start SoC of a measurement that begins at rest, from its open-circuit voltage.

At rest the cell voltage is the open-circuit voltage, and a cell model at zero current settles
to its OCV(SoC). The model is simulated at zero current from a grid of start SoCs (the same
free run ``battery validate`` uses, so any model kind works, no separate OCV table needed); its
settled voltages give the OCV curve, and the measured rest voltage is interpolated on it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from nrmm.cli.errors import CliError

__all__ = ["REST_C_RATE", "REST_SECONDS", "soc_from_rest"]

REST_C_RATE = 0.01  # |current| below 1 % of the capacity per hour counts as rest
REST_SECONDS = 10.0  # the file must begin with at least this long a rest
_GRID = np.linspace(0.0, 1.0, 51)
_SETTLE_SECONDS = 600.0  # the model's relaxation settles well within this at zero current


def soc_from_rest(table: pd.DataFrame, model: Any, source: str) -> float:
    """SoC at the first sample of ``table`` from its rest voltage on ``model``'s OCV curve."""
    t = table["time_s"].to_numpy(float)
    current = table["current_A"].to_numpy(float)
    resting = np.abs(current) <= REST_C_RATE * model.capacity_Ah_
    end = int(np.argmin(resting)) if not resting.all() else resting.size
    if t[max(end - 1, 0)] - t[0] < REST_SECONDS:
        raise CliError(
            "--soc-start rest",
            f"{source} does not begin with a rest of {REST_SECONDS:g} s (|current| <= "
            f"{REST_C_RATE * model.capacity_Ah_:.3g} A)",
            "expected a file that starts at rest, or a number for --soc-start",
        )
    voltage = float(np.median(table["voltage_V"].to_numpy(float)[: max(end, 1)]))
    temperature = float(table["temperature_degC"].iloc[0])
    ocv = np.array([_settled_voltage(model, s, voltage, temperature) for s in _GRID])
    # a model is flat beyond the SoC range it was trained on: keep where its OCV rises
    rising = np.concatenate([[True], np.diff(ocv) > 1e-6])
    grid, ocv = _GRID[rising], ocv[rising]
    if ocv.size < 2 or not np.all(np.diff(ocv) > 0):
        raise CliError(
            "--soc-start rest",
            f"the model's OCV does not rise with SoC at {temperature:g} degC",
            "expected a model with a monotonic OCV, or a number for --soc-start",
        )
    if not ocv[0] <= voltage <= ocv[-1]:
        raise CliError(
            "--soc-start rest",
            f"{source} rests at {voltage:.4g} V, outside the model's OCV {ocv[0]:.4g}.."
            f"{ocv[-1]:.4g} V at {temperature:g} degC (SoC {grid[0]:g}..{grid[-1]:g})",
            "expected a rest voltage of this cell, or a number for --soc-start",
        )
    return float(np.interp(voltage, ocv, grid))


def _settled_voltage(model: Any, soc: float, voltage_V: float, temperature_degC: float) -> float:
    n = round(_SETTLE_SECONDS / model.dt_s_)
    rest = pd.DataFrame(
        {
            "time_s": np.arange(n) * model.dt_s_,
            "current_A": np.zeros(n),
            "voltage_V": np.full(n, voltage_V),
            "temperature_degC": np.full(n, temperature_degC),
            "soc": np.full(n, soc),
        }
    )
    rest.attrs["soc_start"] = soc
    return float(model.simulate(rest)[-1])
