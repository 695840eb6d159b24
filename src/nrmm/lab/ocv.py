"""The virtual cell's true open-circuit voltage on nrmm's SoC definition.

The electrochemical model knows its OCV exactly: ``OCV = U_p(y) - U_n(x)`` with the electrode
stoichiometries ``x`` (graphite) and ``y`` (LFP), shifted by the hysteresis half-gap on the
charge (+) or discharge (−) branch. The stoichiometries follow from the cell's lithium
inventory (constant: PyBaMM's cell has no side reactions) and its charge:

* electrode capacities ``Q = F c_max ε L A`` (A·s) from the parameter values;
* inventory ``n = x Q_n + y Q_p`` from the initial concentrations;
* SoC 1 is the end of the CC-CV charge to ``upper_voltage_V`` on the charge branch (the C/20
  cut-off leaves about 1 mV of overpotential, neglected); SoC ``s`` lies ``(1 - s) C`` below it,
  with ``C`` the capacity check's capacity (nrmm's SoC definition, see docs/conventions.md).

Used to judge what an LMN's local biases (the extracted OCV, section 2.4) get right.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import brentq

from nrmm.lab.cell import LfpCellConfig, parameter_values

__all__ = ["electrode_stoichiometries", "true_ocv"]

FARADAY = 96485.33212
_BRANCHES = (None, "charge", "discharge")


def true_ocv(
    soc: np.ndarray | float,
    capacity_Ah: float,
    branch: str | None = None,
    config: LfpCellConfig | None = None,
) -> np.ndarray:
    """True OCV in V at ``soc`` (0..1 on nrmm's definition, ``capacity_Ah`` from the check).

    ``branch``: ``"charge"`` (after charging), ``"discharge"`` (after discharging) or ``None``
    for the mean of both, the OCV without hysteresis.
    """
    if branch not in _BRANCHES:
        raise ValueError(f"branch: expected one of {_BRANCHES}, got {branch!r}")
    config = LfpCellConfig() if config is None else config
    values = parameter_values(config)
    x, y = electrode_stoichiometries(soc, capacity_Ah, config, values)
    shift = {None: 0.0, "charge": 1.0, "discharge": -1.0}[branch] * config.hysteresis_half_gap_V
    return _ocp(values, "Positive", y) - _ocp(values, "Negative", x) + shift


def electrode_stoichiometries(
    soc: np.ndarray | float,
    capacity_Ah: float,
    config: LfpCellConfig | None = None,
    values: Any | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean stoichiometries ``(x_graphite, y_lfp)`` at ``soc``."""
    config = LfpCellConfig() if config is None else config
    values = parameter_values(config) if values is None else values
    soc = np.atleast_1d(np.asarray(soc, dtype=float))
    if not capacity_Ah > 0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    if not np.isfinite(soc).all():
        raise ValueError("soc: expected finite values")
    q_n, q_p = (
        _electrode_capacity_As(values, "Negative"),
        _electrode_capacity_As(values, "Positive"),
    )
    inventory = (
        float(values["Initial concentration in negative electrode [mol.m-3]"])
        / float(values["Maximum concentration in negative electrode [mol.m-3]"])
        * q_n
        + float(values["Initial concentration in positive electrode [mol.m-3]"])
        / float(values["Maximum concentration in positive electrode [mol.m-3]"])
        * q_p
    )

    def y_of(x: np.ndarray | float) -> np.ndarray | float:
        return (inventory - np.asarray(x) * q_n) / q_p

    def full_charge_gap(x: float) -> float:
        ocv = (
            _ocp(values, "Positive", np.array([y_of(x)]))[0]
            - _ocp(values, "Negative", np.array([x]))[0]
        )
        return float(ocv + config.hysteresis_half_gap_V - config.upper_voltage_V)

    x_low = max(1e-6, (inventory - 0.999999 * q_p) / q_n)
    x_full = brentq(full_charge_gap, x_low, min(0.999999, inventory / q_n), xtol=1e-12)
    x = x_full - (1.0 - soc) * capacity_Ah * 3600.0 / q_n
    y = np.asarray(y_of(x), dtype=float)
    if x.min() <= 0.0 or y.max() >= 1.0:
        raise ValueError(
            f"soc: {soc.min():g} lies beyond the electrodes' range at {capacity_Ah} Ah"
        )
    return x, y


def _electrode_capacity_As(values: Any, domain: str) -> float:
    area = float(values["Electrode height [m]"]) * float(values["Electrode width [m]"])
    area *= float(values["Number of electrodes connected in parallel to make a cell"])
    return (
        FARADAY
        * float(values[f"Maximum concentration in {domain.lower()} electrode [mol.m-3]"])
        * float(values[f"{domain} electrode active material volume fraction"])
        * float(values[f"{domain} electrode thickness [m]"])
        * area
    )


def _ocp(values: Any, domain: str, sto: np.ndarray) -> np.ndarray:
    import pybamm

    function = values[f"{domain} electrode OCP [V]"]
    return np.asarray(function(pybamm.Vector(np.asarray(sto, dtype=float))).evaluate()).ravel()
