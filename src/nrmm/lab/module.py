"""A virtual battery module: ``n_series`` × ``n_parallel`` cells of the virtual LFP cell.

The dissertation's module (section 3.2) is 192S2P of Cell B: 630 V nominal, ±200 A, 8.8 Ah,
passive balancing that only starts after 15 minutes of rest. Simulating 384 electrochemical cells
is neither needed nor fast, so the module is simulated *by representative cells*:

1. Every cell draws a capacity factor and a contact resistance from the seeded cell-to-cell
   variation (:func:`nrmm.lab.cell.draw_cell_variations`). The defaults are a realistic spread
   of new cells of one batch: capacity σ = 2 % and DC resistance σ = 5 % (relative), the upper
   end of what cell-screening studies report for new cylindrical cells (capacity 0.5-2 %,
   resistance 1-5 %; Rumpf et al. 2017, J. Energy Storage 14; Baumhöfer et al. 2014, J. Power
   Sources 247). The resistance spread is carried by the contact resistance, so its σ is
   ``resistance_sd`` times the cell's DC resistance, ``cell_dc_resistance_ohm`` (8 mΩ: the
   virtual cell's voltage step per current step, 10 ms and 1 s after steps of the random
   excitation at 25 °C, contact resistance included).
2. The cells of one parallel group share the group current equally (their terminals are tied;
   the share error of a few per cent from their resistance spread is neglected, see below); a
   group behaves like one cell with the mean capacity factor and the parallel contact resistance
   scaled back to one cell's current.
3. The groups are sorted by capacity factor and binned into ``n_classes`` classes of equal count;
   one PyBaMM cell per class, with the class's mean capacity factor and resistance, stands for all
   its groups. Module voltage = Σ (groups in class) × (class cell voltage) + connection
   resistance × current + sensor offset.

The cost is ``n_classes`` cell simulations, independent of ``n_series``. What it leaves out: the
current imbalance inside a parallel group, and variation within a class (the classes resolve the
spread to ``1/n_classes`` of its range). Passive balancing is off during operation: every
measurement starts from a full charge at which all cells are top-balanced (the procedure of
section 3.1.1 for modules: "fully charged and balanced"), and no excitation contains a rest of
15 minutes.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from nrmm.lab.cell import LfpCellConfig, draw_cell_variations
from nrmm.lab.procedure import ProcedureConfig, full_charge_steps
from nrmm.lab.sensors import SensorModel, apply_sensors
from nrmm.lab.simulator import VirtualCell

__all__ = [
    "ModuleClass",
    "ModuleConfig",
    "VirtualModule",
    "cached_measure_module",
    "measure_module",
    "module_cells",
    "module_sensors",
    "pack_cell_classes",
    "representative_classes",
]


@dataclass(frozen=True)
class ModuleConfig:
    """A virtual module (defaults: the dissertation's 192S2P module of Cell B)."""

    n_series: int = 192
    n_parallel: int = 2
    cell: LfpCellConfig = field(default_factory=LfpCellConfig)
    capacity_sd: float = 0.02
    resistance_sd: float = 0.05
    n_classes: int = 8
    connection_resistance_ohm: float = 0.04
    cell_dc_resistance_ohm: float = 0.008
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_series < 1 or self.n_parallel < 1:
            raise ValueError(
                f"ModuleConfig: expected n_series, n_parallel >= 1, got "
                f"{self.n_series}, {self.n_parallel}"
            )
        if not 1 <= self.n_classes <= self.n_series:
            raise ValueError(f"ModuleConfig.n_classes: expected 1..n_series, got {self.n_classes}")
        if self.capacity_sd < 0 or self.resistance_sd < 0 or self.connection_resistance_ohm < 0:
            raise ValueError("ModuleConfig: spreads and connection resistance must be >= 0")
        if self.resistance_sd > 0 and not self.cell.contact_resistance_ohm > 0:
            raise ValueError(
                "ModuleConfig: a resistance spread needs a cell contact resistance > 0 to carry it"
            )
        if not self.cell_dc_resistance_ohm > 0:
            raise ValueError(
                "ModuleConfig.cell_dc_resistance_ohm: expected > 0, "
                f"got {self.cell_dc_resistance_ohm}"
            )

    @property
    def contact_resistance_sd(self) -> float:
        """σ of the contact resistance relative to its base value (carries ``resistance_sd``)."""
        if self.resistance_sd == 0:
            return 0.0
        return self.resistance_sd * self.cell_dc_resistance_ohm / self.cell.contact_resistance_ohm

    @property
    def nominal_capacity_Ah(self) -> float:
        """Parallel cells times the cell's nominal capacity."""
        return self.n_parallel * self.cell.capacity_Ah

    def to_dict(self) -> dict[str, Any]:
        """As a plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class ModuleClass:
    """One representative cell and the number of parallel groups it stands for."""

    cell: LfpCellConfig
    n_groups: int


class VirtualModule:
    """A module simulated by representative cells (see the module docstring)."""

    def __init__(self, config: ModuleConfig | None = None, ambient_degC: float = 25.0) -> None:
        self.config = ModuleConfig() if config is None else config
        self.classes = representative_classes(self.config)
        self.cells = [
            VirtualCell(c.cell, initial_soc=0.5, ambient_degC=ambient_degC) for c in self.classes
        ]

    def full_charge(self, ambient_degC: float, procedure: ProcedureConfig | None = None) -> None:
        """CC-CV charge every cell to the upper limit: the top-balanced start of a measurement."""
        procedure = ProcedureConfig() if procedure is None else procedure
        for cell in self.cells:
            cell.run_protocol(full_charge_steps(cell.config, procedure), ambient_degC=ambient_degC)

    def apply_current(
        self,
        current_A: np.ndarray,
        dt_s: float,
        ambient_degC: float | np.ndarray | None = None,
        progress: bool = False,
    ) -> pd.DataFrame:
        """Apply a module current profile; true module voltage, mean cell temperature, charge."""
        current = np.asarray(current_A, dtype=float)
        frames = [
            cell.apply_current(
                current / self.config.n_parallel, dt_s, ambient_degC, progress=progress
            )
            for cell in self.cells
        ]
        weights = np.array([c.n_groups for c in self.classes], dtype=float)
        voltage = sum(w * f.voltage_V.to_numpy() for w, f in zip(weights, frames, strict=True))
        voltage = voltage + self.config.connection_resistance_ohm * current
        temperature = (
            sum(w * f.temperature_degC.to_numpy() for w, f in zip(weights, frames, strict=True))
            / weights.sum()
        )
        out = pd.DataFrame(
            {
                "time_s": frames[0].time_s.to_numpy(),
                "current_A": current[: len(frames[0])],
                "voltage_V": voltage,
                "temperature_degC": temperature,
                "ambient_degC": frames[0].ambient_degC.to_numpy(),
            }
        )
        for k, frame in enumerate(frames):
            out[f"cell_voltage_class{k}_V"] = frame.voltage_V.to_numpy()
        out.attrs["class_groups"] = [int(w) for w in weights]
        return out


def module_cells(config: ModuleConfig) -> list[LfpCellConfig]:
    """The module's ``n_series * n_parallel`` cells (row-major: group by group), seeded."""
    return draw_cell_variations(
        config.n_series * config.n_parallel,
        config.seed,
        config.capacity_sd,
        config.contact_resistance_sd,
        base=config.cell,
    )


def representative_classes(config: ModuleConfig) -> list[ModuleClass]:
    """Bin the module's parallel groups by capacity into ``n_classes`` representative cells."""
    cells = module_cells(config)
    capacity = np.array([c.capacity_factor for c in cells]).reshape(
        config.n_series, config.n_parallel
    )
    resistance = np.array([c.contact_resistance_ohm for c in cells]).reshape(
        config.n_series, config.n_parallel
    )
    group_capacity = capacity.mean(axis=1)
    # p resistances in parallel carry p times one cell's current: R_cell_equiv = p * R_parallel
    group_resistance = config.n_parallel / np.sum(1.0 / np.maximum(resistance, 1e-12), axis=1)
    order = np.argsort(group_capacity)
    classes = []
    for members in np.array_split(order, config.n_classes):
        cell = LfpCellConfig(
            **{
                **config.cell.to_dict(),
                "capacity_factor": float(group_capacity[members].mean()),
                "contact_resistance_ohm": float(group_resistance[members].mean()),
            }
        )
        classes.append(ModuleClass(cell, len(members)))
    return classes


def pack_cell_classes(config: ModuleConfig | None = None) -> list[tuple[int, float, float]]:
    """The module's spread as the plant pack's cell classes (``[battery] cell_class_*``).

    Per class of :func:`representative_classes`: its parallel groups (series positions), its
    capacity factor, and its DC resistance over the nominal cell's,
    ``1 + (R_contact,class − R_contact,nominal) / cell_dc_resistance_ohm``: the same relative
    resistance spread, as a factor on the current-dependent voltage of an identified cell model
    (:class:`nrmm.powertrain.lmn_pack.CellClass`).
    """
    config = ModuleConfig() if config is None else config
    nominal = config.cell.contact_resistance_ohm
    return [
        (
            c.n_groups,
            c.cell.capacity_factor,
            1.0 + (c.cell.contact_resistance_ohm - nominal) / config.cell_dc_resistance_ohm,
        )
        for c in representative_classes(config)
    ]


def module_sensors(sensors: SensorModel, n_series: int) -> SensorModel:
    """A module's sensors: the cell tester's noise scaled to the module voltage range."""
    return SensorModel(
        **{
            **sensors.to_dict(),
            "voltage_noise_V": sensors.voltage_noise_V * n_series**0.5,
            "voltage_step_V": sensors.voltage_step_V * n_series,
        }
    )


def measure_module(
    module: VirtualModule,
    current_A: np.ndarray,
    dt_s: float,
    initial_soc: float,
    capacity_Ah: float,
    temperature_degC: float = 25.0,
    sensors: SensorModel | None = None,
    voltage_offset_V: float = 0.0,
    seed: int = 0,
    progress: bool = False,
) -> pd.DataFrame:
    """The module procedure: full charge (balanced), 1C to ``initial_soc``, rest, the profile.

    ``capacity_Ah`` is the module capacity the SoC reference is counted with (e.g. its nominal
    8.8 Ah, or a capacity check); ``voltage_offset_V`` is a constant voltage sensor offset.
    """
    sensors = SensorModel() if sensors is None else sensors
    module.full_charge(temperature_degC)
    discharge_s = (1.0 - initial_soc) * 3600.0
    one_c = -module.config.nominal_capacity_Ah
    prep = np.concatenate([np.full(round(discharge_s), one_c), np.zeros(1800)])
    module.apply_current(prep, 1.0, temperature_degC)
    true = module.apply_current(current_A, dt_s, temperature_degC, progress=progress)
    table = apply_sensors(true, module_sensors(sensors, module.config.n_series), seed)
    table["voltage_V"] = table["voltage_V"] + voltage_offset_V
    table["time_s"] = dt_s * np.arange(len(table))
    counted = (prep.sum() * 1.0 + np.cumsum(current_A[: len(table)]) * dt_s) / 3600.0
    table["soc"] = 1.0 + counted / capacity_Ah
    table.attrs.update(
        capacity_Ah=float(capacity_Ah),
        n_series=module.config.n_series,
        n_parallel=module.config.n_parallel,
        class_groups=true.attrs["class_groups"],
        voltage_offset_V=float(voltage_offset_V),
    )
    return table


def cached_measure_module(
    config: ModuleConfig,
    current_A: np.ndarray,
    dt_s: float,
    initial_soc: float,
    capacity_Ah: float,
    temperature_degC: float = 25.0,
    sensors: SensorModel | None = None,
    voltage_offset_V: float = 0.0,
    seed: int = 0,
    cache_dir: str | os.PathLike[str] | None = None,
) -> pd.DataFrame:
    """:func:`measure_module` on a fresh :class:`VirtualModule` of ``config``, cached on disk.

    The key holds the lab version, the module configuration, the sensors, the current profile
    (its hash), the sampling, the start SoC, the counting capacity, the temperature, the offset
    and the seed (the cache of :mod:`nrmm.lab.runs`, ``$NRMM_CACHE``).
    """
    from nrmm.lab.runs import LAB_VERSION, RunCache

    sensors = SensorModel() if sensors is None else sensors
    current = np.asarray(current_A, dtype=float)
    cache = RunCache(cache_dir)
    key = cache.key(
        {
            "lab": LAB_VERSION,
            "run": "module",
            "module": config.to_dict(),
            "sensors": sensors.to_dict(),
            "current": hashlib.sha256(np.ascontiguousarray(current).tobytes()).hexdigest(),
            "dt_s": float(dt_s),
            "initial_soc": float(initial_soc),
            "capacity_Ah": float(capacity_Ah),
            "temperature_degC": float(temperature_degC),
            "voltage_offset_V": float(voltage_offset_V),
            "seed": int(seed),
        }
    )
    table = cache.load_table(key)
    if table is None:
        table = measure_module(
            VirtualModule(config, ambient_degC=temperature_degC),
            current,
            dt_s,
            initial_soc,
            capacity_Ah,
            temperature_degC,
            sensors,
            voltage_offset_V,
            seed,
        )
        cache.store_table(key, table)
    return table
