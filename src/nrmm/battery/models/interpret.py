r"""Interpretation of an LMN cell model: R_int and V0 lookup tables (section 2.4, Fig. 2.8).

At an operating point ``z`` (SoC, temperature, hysteresis state or current sign) the network is
the *frozen* linear model with the interpolated parameters ``ϑ(z) = Σ_i Φ_i(z) ϑ_i``. Its
steady state with constant inputs (the relaxation input is zero in steady state, eq. 2.7) is

.. math::
    \bar y = \frac{\sum_l \bar b_l\, \bar u_l + b_0}{1 - \sum_j a_j},
    \qquad \bar b_l = \sum_{m=0}^{m_l} b_{l,m}

in normalised units; a low-passed current (``current_lp_…``) equals the current in steady
state, so its coefficients add to the current's. Transformed back to physical units, the
steady-state gain from the current is the internal resistance (positive: the voltage rises
with charging current) and the steady state at zero current is the open-circuit voltage:

.. math::
    R_{int} = \frac{\bar b_{I}}{1 - \sum_j a_j}\,\frac{V_{hi} - V_{lo}}{I_{hi} - I_{lo}},
    \qquad V_0 = \bar y\big|_{I = 0}

The SoC lags of the regressor are not equal under a constant current (``soc(k-j) = soc(k) -
j ΔSoC``, ΔSoC from eq. 2.33); their difference is proportional to the current and is part of
the steady-state gain (with two nearly collinear SoC lags, LS may put current information there).

With knee terms (:func:`~nrmm.battery.models.features.knee_factor`) ``κ`` is taken at the
operating point's SoC, its products with a current-like input are that input times ``κ``, and
their coefficients add ``κ`` times to the current's gain (κ's own change with the SoC under the
current is left out, as the SoC's).

``V0`` per hysteresis branch and their mean (the OCV "between the charge and the discharge
curve", as the dissertation compares it) are exported.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from nrmm.battery.models.features import (
    HYST_COLUMN,
    KNEE_COLUMN,
    OCV_COLUMN,
    OVERPOTENTIAL_COLUMN,
    RELAX_COLUMN,
    SOC_COLUMN,
    knee_column,
    knee_factor,
    lowpass_column,
    ocv_curve_value,
    overpotential_current,
    overpotential_slope,
)
from nrmm.battery.models.lmn import OUTPUT_COLUMN
from nrmm.battery.models.validity import validity

__all__ = ["lookup_tables", "steady_state"]

CURRENT, TEMPERATURE = "current_A", "temperature_degC"


def steady_state(
    model: Any,
    soc: ArrayLike,
    temperature_degC: ArrayLike,
    branch: float,
    current_A: float = 0.0,
    partition_current_A: float | None = None,
) -> dict[str, np.ndarray]:
    """Steady-state voltage and internal resistance of the frozen local linear model.

    Parameters
    ----------
    model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel`.
    soc, temperature_degC
        Operating points (broadcast together).
    branch
        +1 (charge) or -1 (discharge): the hysteresis state, or the sign of the current where
        the current itself is a partition variable (Γ3).
    current_A
        Current of the steady state (0 for the OCV).
    partition_current_A
        Magnitude of the current used for the *partition* variable ``current_A`` (Γ3);
        default: 1C (``capacity_Ah`` A).

    Returns
    -------
    dict
        ``voltage_V`` and ``r_int_ohm``, arrays of the broadcast shape.
    """
    if branch not in (-1.0, 1.0):
        raise ValueError(f"branch: expected +1 (charge) or -1 (discharge), got {branch}")
    net = model.network_
    soc_b, temp_b = np.broadcast_arrays(np.asarray(soc, float), np.asarray(temperature_degC, float))
    shape = soc_b.shape
    magnitude = model.capacity_Ah_ if partition_current_A is None else abs(partition_current_A)
    values = {
        SOC_COLUMN: soc_b.ravel(),
        TEMPERATURE: temp_b.ravel(),
        HYST_COLUMN: np.full(soc_b.size, float(branch)),
        CURRENT: np.full(soc_b.size, branch * magnitude),
        RELAX_COLUMN: np.zeros(soc_b.size),
    }
    unknown = [c for c in net.partition_columns if c not in values]
    if unknown:
        raise ValueError(f"steady_state: cannot place partition column(s) {unknown}")
    z = np.column_stack([net.normalise(c, values[c]) for c in net.partition_columns])
    theta = validity(z, net.lower, net.upper, net.k_sigma) @ net.theta  # ϑ(z), (K, p)
    slices = net.parameter_slices()
    denominator = 1.0 - theta[:, slices["output"]].sum(axis=1)
    numerator = theta[:, slices["bias"]].sum(axis=1)
    lowpass = [lowpass_column(t) for t in getattr(model.structure_, "lowpass_time_constants_s", ())]
    current_like = {CURRENT, *lowpass}  # equal to the current in steady state
    steady_current = np.full(soc_b.size, float(current_A))
    steady_inputs = {**values, **dict.fromkeys(current_like, steady_current)}
    gains = dict.fromkeys(current_like, np.ones(soc_b.size))  # ∂input/∂current
    knee_soc = getattr(model.structure_, "knee_soc", None)
    if knee_soc is not None:  # κ at the SoC; its products with the current-like inputs
        knee = knee_factor(soc_b.ravel(), knee_soc)
        steady_inputs[KNEE_COLUMN] = knee
        for column in current_like:
            steady_inputs[knee_column(column)] = steady_current * knee
            gains[knee_column(column)] = knee
    ocv_curve = getattr(model.structure_, "ocv_curve", None)
    if ocv_curve is not None:
        steady_inputs[OCV_COLUMN] = ocv_curve_value(soc_b.ravel(), ocv_curve)
    scale = getattr(model.structure_, "overpotential_scale_A", None)
    if scale is not None:  # I0·asinh(I/I0) at the steady current, its slope the gain
        steady_inputs[OVERPOTENTIAL_COLUMN] = overpotential_current(steady_current, scale)
        gains[OVERPOTENTIAL_COLUMN] = overpotential_slope(steady_current, scale)
    gain_current = np.zeros(soc_b.size)
    eta = model.coulombic_efficiency_ if branch > 0 else 1.0
    soc_rate = eta * net.dt_s / (3600.0 * model.capacity_Ah_)  # ΔSoC per sample per A, eq. 2.33
    for term in net.inputs:
        b = theta[:, slices[term.column]]
        if term.column not in steady_inputs:
            raise ValueError(f"steady_state: no steady value for input {term.column!r}")
        numerator += b.sum(axis=1) * net.normalise(term.column, steady_inputs[term.column])
        low, high = net.scalers[term.column]
        if term.column in gains:
            gain_current += b.sum(axis=1) * gains[term.column] / (high - low)
        elif term.column == SOC_COLUMN:
            # under constant current the SoC lags differ: soc(k-j) = soc(k) - j ΔSoC
            lags = term.delay + np.arange(term.order + 1)
            gain_current -= (b @ lags) * soc_rate / (high - low)
    v_low, v_high = net.scalers[OUTPUT_COLUMN]
    y_norm = numerator / denominator
    return {
        "voltage_V": (y_norm * (v_high - v_low) + v_low).reshape(shape),
        "r_int_ohm": (gain_current / denominator * (v_high - v_low)).reshape(shape),
    }


def lookup_tables(
    model: Any,
    soc_grid: ArrayLike | None = None,
    temperature_grid_degC: ArrayLike | None = None,
    partition_current_A: float | None = None,
    resistance_current_A: float | None = None,
) -> dict[str, Any]:
    """R_int(SoC, T, current sign) and V0(SoC, T) lookup tables in physical units.

    Defaults: SoC 0.05..0.95 in steps of 0.05, the temperature range of the training data in
    5 steps. Arrays are indexed ``[soc, temperature]``. R_int is the steady-state gain at zero
    current (section 2.4), or with ``resistance_current_A`` the chord from zero to that current
    magnitude on each branch (``(V(±I) − V(0)) / ±I``), which differs where the model is
    nonlinear in the current (the asinh term of ``overpotential_scale_A``).

    Returns
    -------
    dict
        ``soc``, ``temperature_degC``, ``r_int_charge_ohm``, ``r_int_discharge_ohm``,
        ``v0_charge_V``, ``v0_discharge_V``, ``v0_V`` (their mean), as nested lists.
    """
    net = model.network_
    soc = np.arange(0.05, 0.951, 0.05) if soc_grid is None else np.asarray(soc_grid, float)
    if temperature_grid_degC is None:
        low, high = net.scalers.get(TEMPERATURE, (25.0, 26.0))
        temps = np.linspace(low, high, 5) if TEMPERATURE in net.scalers else np.array([25.0])
    else:
        temps = np.asarray(temperature_grid_degC, float)
    s, t = np.meshgrid(soc, temps, indexing="ij")
    charge = steady_state(model, s, t, 1.0, partition_current_A=partition_current_A)
    discharge = steady_state(model, s, t, -1.0, partition_current_A=partition_current_A)
    if resistance_current_A is not None:
        if not resistance_current_A > 0.0:
            raise ValueError(
                f"resistance_current_A: expected a positive current, got {resistance_current_A!r}"
            )
        for branch, table in ((1.0, charge), (-1.0, discharge)):
            current = branch * float(resistance_current_A)
            loaded = steady_state(
                model, s, t, branch, current, partition_current_A=partition_current_A
            )
            table["r_int_ohm"] = (loaded["voltage_V"] - table["voltage_V"]) / current
    return {
        "soc": soc.tolist(),
        "temperature_degC": temps.tolist(),
        "r_int_charge_ohm": charge["r_int_ohm"].tolist(),
        "r_int_discharge_ohm": discharge["r_int_ohm"].tolist(),
        "v0_charge_V": charge["voltage_V"].tolist(),
        "v0_discharge_V": discharge["voltage_V"].tolist(),
        "v0_V": (0.5 * (charge["voltage_V"] + discharge["voltage_V"])).tolist(),
    }
