"""The virtual LFP power cell: PyBaMM ``Prada2013`` made into the dissertation's Cell B.

Cell B (section 3.2) is a cylindrical LFP power cell, 4.4 Ah, 3.3 V, with peaks above 100 A.
:func:`parameter_values` builds it from PyBaMM's A123 LFP set ``Prada2013`` (2.3 Ah) by
documented changes, each stated with what it does:

1. **Capacity 4.4 Ah by electrode area**: the electrode height is multiplied by
   ``capacity_Ah / 2.3``; capacity and current scale together, resistances inversely.
2. **A power cell**: Prada2013 is an energy-type set whose graphite side limits the rate
   (1.94 Ah at 1C but 0.60 Ah at 10C with SPMe). The negative particle diffusivity is
   multiplied by ``negative_diffusivity_factor`` (default 10); the rate capability this gives
   is measured by ``experiments/exp_lab.py`` (its results page, docs/results/lab.md).
3. **Lumped thermal model** (``"thermal": "lumped"``). Prada2013 lacks the thermal keys: the
   missing ones are taken from ``Chen2020``; then all specific heat capacities are scaled so the
   cell's total heat capacity is ``heat_capacity_J_K`` (833.34 J/K) and the heat transfer
   coefficient is set so ``h A = heat_transfer_W_K`` (3.686 W/K), Cell B's values (section 3.5).
4. **One-state hysteresis** on the positive electrode (PyBaMM's
   ``("single", "one-state hysteresis")``, Axen et al. 2022): lithiation and delithiation
   branches are the Prada2013 OCP minus / plus ``hysteresis_half_gap_V``.
5. **Cell-to-cell variation**: ``capacity_factor`` scales the electrode height again (capacity),
   ``contact_resistance_ohm`` adds a series resistance (PyBaMM's contact resistance option),
   so that cells of a module can differ in both.

PyBaMM's current is positive on discharge; nrmm's is positive on charge. The conversion
happens in :mod:`nrmm.lab.simulator` only.

References
----------
Prada, E. et al. (2013), J. Electrochem. Soc. 160(4), A616-A628.
Axen, J. B., Zhang, X., Bazant, M. Z. (2022), Joule 6(10).
Unger, J. (2015), dissertation, TU Wien, sections 3.2 and 3.5.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "PRADA2013_CAPACITY_AH",
    "LfpCellConfig",
    "draw_cell_variations",
    "parameter_values",
    "pybamm_model",
    "quiet_pybamm",
    "total_heat_capacity_J_K",
]

PRADA2013_CAPACITY_AH = 2.3
_MODELS = ("spme", "dfn")
_HYSTERESIS_WARNING = "The definition of the hysteresis decay rate parameter has changed"


@dataclass(frozen=True)
class LfpCellConfig:
    """Hyperparameters of the virtual LFP cell (defaults: the dissertation's Cell B).

    Parameters
    ----------
    capacity_Ah
        Nominal capacity the Prada2013 cell is scaled to by electrode area.
    negative_diffusivity_factor
        Multiplier of the graphite particle diffusivity (power-cell rate capability).
    hysteresis_half_gap_V
        Half the gap between delithiation and lithiation OCP branches.
    hysteresis_decay_rate
        PyBaMM's dimensionless hysteresis decay rate (v25.10 definition): the branch is
        reached after a stoichiometry change of about ``1 / rate``.
    heat_capacity_J_K, heat_transfer_W_K
        Lumped thermal parameters of the whole cell (Cell B, section 3.5).
    capacity_factor
        Cell-to-cell variation of capacity (1.0 for the nominal cell).
    contact_resistance_ohm
        Extra series resistance (tabs, welds); varies from cell to cell.
    lower_voltage_V, upper_voltage_V
        Voltage window of the procedure (CC-CV charge, capacity-check discharge). The bench
        stops a profile outside ``lower_voltage_V - 0.1 .. upper_voltage_V + 0.2`` (pulse
        limits: an LFP power cell takes short charge pulses up to about 3.8 V).
    model
        ``"spme"`` (default) or ``"dfn"``.
    """

    capacity_Ah: float = 4.4
    negative_diffusivity_factor: float = 10.0
    hysteresis_half_gap_V: float = 0.015
    hysteresis_decay_rate: float = 50.0
    heat_capacity_J_K: float = 833.34
    heat_transfer_W_K: float = 3.686
    capacity_factor: float = 1.0
    contact_resistance_ohm: float = 0.002
    lower_voltage_V: float = 2.0
    upper_voltage_V: float = 3.6
    model: str = "spme"

    def __post_init__(self) -> None:
        positive = (
            "capacity_Ah",
            "negative_diffusivity_factor",
            "hysteresis_decay_rate",
            "heat_capacity_J_K",
            "heat_transfer_W_K",
            "capacity_factor",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"LfpCellConfig.{name}: expected a positive number, got {value!r}")
        if not 0.0 <= self.hysteresis_half_gap_V < 0.1:
            raise ValueError(
                f"LfpCellConfig.hysteresis_half_gap_V: expected 0..0.1 V, "
                f"got {self.hysteresis_half_gap_V!r}"
            )
        if not self.contact_resistance_ohm >= 0.0:
            raise ValueError(
                f"LfpCellConfig.contact_resistance_ohm: expected >= 0, "
                f"got {self.contact_resistance_ohm!r}"
            )
        if not 1.5 <= self.lower_voltage_V < self.upper_voltage_V <= 4.0:
            raise ValueError(
                "LfpCellConfig: expected 1.5 <= lower_voltage_V < upper_voltage_V <= 4.0 V for "
                f"LFP, got {self.lower_voltage_V!r}..{self.upper_voltage_V!r}"
            )
        if self.model not in _MODELS:
            raise ValueError(f"LfpCellConfig.model: expected one of {_MODELS}, got {self.model!r}")

    def to_dict(self) -> dict[str, Any]:
        """All hyperparameters as a plain dict (for cache keys and result metadata)."""
        return asdict(self)


def pybamm_model(config: LfpCellConfig) -> Any:
    """A fresh PyBaMM model of the cell: SPMe or DFN, lumped thermal, positive hysteresis."""
    import pybamm

    options = {
        "open-circuit potential": ("single", "one-state hysteresis"),
        "thermal": "lumped",
        "contact resistance": "true",
        # PyBaMM's default since 26.x (false before): stated so that the cell, and the models
        # identified on it (the shipped plant cell), do not change with the installed version
        "heat of mixing": "true",
    }
    cls = pybamm.lithium_ion.SPMe if config.model == "spme" else pybamm.lithium_ion.DFN
    with quiet_pybamm():
        return cls(options)


def parameter_values(config: LfpCellConfig, model: Any | None = None) -> Any:
    """PyBaMM parameter values of the virtual cell (see the module docstring for each change)."""
    import pybamm

    model = pybamm_model(config) if model is None else model
    values = pybamm.ParameterValues("Prada2013")
    chen = pybamm.ParameterValues("Chen2020")
    missing = [k for k in model.get_parameter_info() if k not in values.keys()]
    _add_parameters(values, {k: chen[k] for k in missing if k in chen.keys()})
    area = config.capacity_Ah / PRADA2013_CAPACITY_AH * config.capacity_factor
    values["Electrode height [m]"] = values["Electrode height [m]"] * area
    values["Nominal cell capacity [A.h]"] = config.capacity_Ah * config.capacity_factor
    values["Negative particle diffusivity [m2.s-1]"] = (
        values["Negative particle diffusivity [m2.s-1]"] * config.negative_diffusivity_factor
    )
    # hard limits of the bench for pulses; the procedure's CC-CV window is lower..upper_voltage_V
    values["Lower voltage cut-off [V]"] = config.lower_voltage_V - 0.1
    values["Upper voltage cut-off [V]"] = config.upper_voltage_V + 0.2
    values["Contact resistance [Ohm]"] = config.contact_resistance_ohm
    _add_parameters(values, _hysteresis_parameters(values, config))
    _set_thermal(values, config)
    return values


def _add_parameters(values: Any, new: dict[str, Any]) -> None:
    """``values.update(new)`` allowing new keys, across PyBaMM's two spellings of that."""
    import inspect

    if "check_already_exists" in inspect.signature(values.update).parameters:
        values.update(new, check_already_exists=False)  # PyBaMM < 26
    else:
        values.update(new)  # PyBaMM >= 26 adds new keys by default (strict=False)


def total_heat_capacity_J_K(values: Any) -> float:
    """Total heat capacity of the lumped cell, ``rho_c_p_eff * V_cell``, as PyBaMM computes it."""
    layers = (
        ("Negative current collector", "Negative current collector thickness [m]"),
        ("Negative electrode", "Negative electrode thickness [m]"),
        ("Separator", "Separator thickness [m]"),
        ("Positive electrode", "Positive electrode thickness [m]"),
        ("Positive current collector", "Positive current collector thickness [m]"),
    )
    total, thickness = 0.0, 0.0
    for name, key in layers:
        rho = _constant(values[f"{name} density [kg.m-3]"])
        c_p = _constant(values[f"{name} specific heat capacity [J.kg-1.K-1]"])
        length = float(values[key])
        total += rho * c_p * length
        thickness += length
    return total / thickness * float(values["Cell volume [m3]"])


def draw_cell_variations(
    n_cells: int,
    seed: int,
    capacity_sd: float = 0.01,
    resistance_sd: float = 0.1,
    base: LfpCellConfig | None = None,
) -> list[LfpCellConfig]:
    """``n_cells`` configurations with seeded cell-to-cell variation.

    Capacity factors are normal around 1 with relative standard deviation ``capacity_sd``;
    contact resistances normal around the base value with relative ``resistance_sd``
    (clipped at zero). The same seed gives the same cells.
    """
    if n_cells < 1:
        raise ValueError(f"n_cells: expected at least 1, got {n_cells}")
    base = LfpCellConfig() if base is None else base
    rng = np.random.default_rng(seed)
    capacity = 1.0 + capacity_sd * rng.standard_normal(n_cells)
    resistance = base.contact_resistance_ohm * (1.0 + resistance_sd * rng.standard_normal(n_cells))
    return [
        LfpCellConfig(
            **{
                **base.to_dict(),
                "capacity_factor": float(c) * base.capacity_factor,
                "contact_resistance_ohm": float(max(r, 0.0)),
            }
        )
        for c, r in zip(capacity, resistance, strict=True)
    ]


@contextlib.contextmanager
def quiet_pybamm() -> Iterator[None]:
    """Silence PyBaMM's notice that its hysteresis decay-rate definition changed in v25.10.

    Our rate is set for the new definition. PyBaMM installs a module-level "once" filter for
    the notice when it is first imported, which would outrank an ignore filter set earlier, so
    PyBaMM is imported first.
    """
    import pybamm  # noqa: F401

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_HYSTERESIS_WARNING)
        yield


def _hysteresis_parameters(values: Any, config: LfpCellConfig) -> dict[str, Any]:
    ocp = values["Positive electrode OCP [V]"]
    gap = config.hysteresis_half_gap_V
    rate = config.hysteresis_decay_rate

    def lithiation(sto: Any) -> Any:  # discharge branch: lower potential
        return ocp(sto) - gap

    def delithiation(sto: Any) -> Any:  # charge branch: higher potential
        return ocp(sto) + gap

    def decay(sto: Any, temperature: Any) -> Any:
        return rate + 0.0 * sto

    return {
        "Positive electrode lithiation OCP [V]": lithiation,
        "Positive electrode delithiation OCP [V]": delithiation,
        "Positive particle lithiation hysteresis decay rate": decay,
        "Positive particle delithiation hysteresis decay rate": decay,
        # after the full charge that starts every measurement, the cell sits on its charge branch
        "Initial hysteresis state in positive electrode": 1.0,
    }


def _set_thermal(values: Any, config: LfpCellConfig) -> None:
    factor = config.heat_capacity_J_K / total_heat_capacity_J_K(values)
    for name in (
        "Negative current collector",
        "Negative electrode",
        "Separator",
        "Positive electrode",
        "Positive current collector",
    ):
        key = f"{name} specific heat capacity [J.kg-1.K-1]"
        values[key] = _constant(values[key]) * factor
    area = float(values["Cell cooling surface area [m2]"])
    values["Total heat transfer coefficient [W.m-2.K-1]"] = config.heat_transfer_W_K / area


def _constant(value: Any) -> float:
    if callable(value):
        raise ValueError(f"expected a constant thermal parameter, got the function {value!r}")
    return float(value)
