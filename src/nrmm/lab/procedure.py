"""The measurement procedure of section 3.1.1 as code.

1. Initial capacity check at 25 °C: eight charge/discharge cycles at rates from 4C down to 1C;
   the capacity is the discharge of the last (1C) cycle, and discharge over the following
   recharge gives a charge efficiency per cycle (:func:`capacity_check`; PyBaMM's cell has no
   side reactions, so this measures 1 up to the solver's tolerance).
2. Set the chamber temperature, 3. fully charge the cell (CC-CV to the upper voltage limit,
   then a rest), 4. discharge at 1C to the initial SoC and rest, 5. apply the excitation
   (:func:`measure`). 6./7. Repeat per signal and per temperature: each call of :func:`measure`
   starts from a fresh cell, whose history the full charge erases anyway.

SoC 1 is the end of the full charge; the reference ``soc`` is coulomb-counted from there with
the capacity of the capacity check of the same virtual cell, from the true (noise-free) current.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.excitation import Signal
from nrmm.lab.sensors import SensorModel, apply_sensors
from nrmm.lab.simulator import VirtualCell

__all__ = ["CAPACITY_CHECK_RATES", "CapacityCheck", "ProcedureConfig", "capacity_check", "measure"]

CAPACITY_CHECK_RATES = tuple(float(r) for r in np.linspace(4.0, 1.0, 8))


@dataclass(frozen=True)
class ProcedureConfig:
    """Rates and rests of the procedure (defaults as in section 3.1.1 where it says)."""

    charge_crate: float = 1.0
    cv_cutoff_crate: float = 0.05
    discharge_crate: float = 1.0
    rest_after_charge_s: float = 1800.0
    rest_before_signal_s: float = 1800.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(
                    f"ProcedureConfig.{name}: expected a positive number, got {value!r}"
                )


@dataclass(frozen=True)
class CapacityCheck:
    """Result of the initial capacity check."""

    capacity_Ah: float
    rates_C: tuple[float, ...]
    discharge_Ah: tuple[float, ...]
    charge_efficiency: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        """As a plain dict."""
        return asdict(self)

    @property
    def coulombic_efficiency(self) -> float:
        """The mean charge efficiency of the cycles, at most 1 (η_cha of eq. 4.19 for this
        cell; the solver's tolerance leaves it a few 1e-7 above 1)."""
        return min(1.0, float(np.mean(self.charge_efficiency)))


def full_charge_steps(config: LfpCellConfig, procedure: ProcedureConfig) -> list[str]:
    """PyBaMM steps of the CC-CV full charge and the rest after it."""
    return [
        f"Charge at {procedure.charge_crate}C until {config.upper_voltage_V} V",
        f"Hold at {config.upper_voltage_V} V until {procedure.cv_cutoff_crate}C",
        f"Rest for {procedure.rest_after_charge_s} seconds",
    ]


def capacity_check(
    cell: VirtualCell,
    rates_C: tuple[float, ...] = CAPACITY_CHECK_RATES,
    temperature_degC: float = 25.0,
    procedure: ProcedureConfig | None = None,
) -> tuple[CapacityCheck, pd.DataFrame]:
    """Eight CC-CV charge / CC discharge cycles from 4C to 1C; capacity from the last one."""
    procedure = ProcedureConfig() if procedure is None else procedure
    cfg = cell.config
    steps: list[str] = []
    for rate in rates_C:
        steps += [
            f"Charge at {rate}C until {cfg.upper_voltage_V} V",
            f"Hold at {cfg.upper_voltage_V} V until {procedure.cv_cutoff_crate}C",
            "Rest for 600 seconds",
            f"Discharge at {rate}C until {cfg.lower_voltage_V} V",
            "Rest for 600 seconds",
        ]
    steps += full_charge_steps(cfg, procedure)[:2]  # refill after the last discharge
    frame = cell.run_protocol(steps, ambient_degC=temperature_degC, period_s=1.0)
    charges = np.asarray(frame.attrs["step_charge_As"]) / 3600.0
    per_cycle = charges[:-2].reshape(len(rates_C), 5)
    discharged = -per_cycle[:, 3]
    # a discharge and the charge right after it run between the same two states (full, and
    # empty at that rate), so their ratio is the coulombic efficiency of that cycle
    refilled = np.concatenate([per_cycle[1:, 0] + per_cycle[1:, 1], [charges[-2] + charges[-1]]])
    result = CapacityCheck(
        capacity_Ah=float(discharged[-1]),
        rates_C=tuple(rates_C),
        discharge_Ah=tuple(float(q) for q in discharged),
        charge_efficiency=tuple(float(q) for q in discharged / refilled),
    )
    return result, frame


def measure(
    signal: Signal,
    capacity_Ah: float,
    temperature_degC: float = 25.0,
    config: LfpCellConfig | None = None,
    sensors: SensorModel | None = None,
    procedure: ProcedureConfig | None = None,
    seed: int = 0,
    progress: bool = False,
) -> pd.DataFrame:
    """Steps 2-5 of the procedure on a fresh cell: the measurement table of ``signal``.

    Parameters
    ----------
    signal
        The excitation.
    capacity_Ah
        Capacity from the capacity check of this virtual cell (SoC reference).
    temperature_degC
        Chamber temperature (the signal's own ambient profile, if any, replaces it while the
        signal runs).
    config, sensors, procedure
        Cell, sensor effects and procedure settings (defaults: Cell B, a good tester, 1C).
    seed
        Seed of the sensor noise.

    Returns
    -------
    pandas.DataFrame
        ``time_s`` (0 at the first sample, step ``signal.dt_s``), ``current_A``, ``voltage_V``,
        ``temperature_degC`` (measured), ``ambient_degC``, ``soc`` (reference); ``attrs`` state
        the capacity used, the interpolation and its charge error, the true temperature rise.
    """
    config = LfpCellConfig() if config is None else config
    sensors = SensorModel() if sensors is None else sensors
    procedure = ProcedureConfig() if procedure is None else procedure
    if not capacity_Ah > 0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    cell = VirtualCell(config, initial_soc=0.5, ambient_degC=temperature_degC)
    prep = cell.run_protocol(full_charge_steps(config, procedure), ambient_degC=temperature_degC)
    full_As = float(prep.charge_As.iloc[-1])
    discharge_s = (
        (1.0 - signal.initial_soc)
        * 3600.0
        / procedure.discharge_crate
        * capacity_Ah
        / (config.capacity_Ah * config.capacity_factor)
    )
    steps = [f"Rest for {procedure.rest_before_signal_s} seconds"]
    if discharge_s > 0:
        steps.insert(0, f"Discharge at {procedure.discharge_crate}C for {discharge_s} seconds")
    before = cell.run_protocol(steps, ambient_degC=temperature_degC)
    start_As = float(before.charge_As.iloc[-1])
    true = cell.apply_current(signal.current_A, signal.dt_s, signal.ambient_degC, progress=progress)
    table = apply_sensors(true, sensors, seed)
    table["time_s"] = signal.dt_s * np.arange(len(table))
    counted_As = start_As - full_As + np.cumsum(signal.current_A) * signal.dt_s
    table["soc"] = 1.0 + counted_As / (3600.0 * capacity_Ah)
    table = table.drop(columns="charge_As")
    table.attrs.update(
        capacity_Ah=float(capacity_Ah),
        capacity_source="capacity check of the same virtual cell (8 cycles 4C->1C, last at 1C)",
        initial_soc=float(table["soc"].iloc[0]),
        signal=signal.name,
        interpolation=true.attrs["interpolation"],
        charge_error_Ah=float(true.attrs["charge_error_Ah"]),
        temperature_rise_K=float((true.temperature_degC - true.ambient_degC).max()),
        chamber_degC=float(temperature_degC),
    )
    return table
