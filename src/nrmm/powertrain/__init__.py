"""Powertrain plant models: engine, ISG + inverter, battery pack, shaft (eq. 4.4-4.6), plants.

Parameters come from ``nrmm/config/powertrain.toml`` (Table 5.1) via
:func:`load_powertrain_config`; the engine and ISG maps are package data under ``nrmm/data``.
"""

from nrmm.powertrain.current_fit import CurrentSurfaceFit
from nrmm.powertrain.engine import EMISSION_SPECIES, Engine
from nrmm.powertrain.isg import Isg
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.powertrain.pack import (
    LFP_CELL_TABLES,
    BatteryPack,
    CellTables,
    EquivalentCircuitPack,
    PackState,
)
from nrmm.powertrain.parameters import (
    BatteryParameters,
    ControllerParameters,
    EngineParameters,
    GovernorParameters,
    IsgParameters,
    PowertrainConfig,
    ShaftParameters,
    load_powertrain_config,
    rpm_to_rad_s,
)
from nrmm.powertrain.plants import ConventionalPlant, ParallelHybridPlant, PlantState
from nrmm.powertrain.shaft import Shaft, first_order_lag_step, shaft_speed_step

__all__ = [
    "EMISSION_SPECIES",
    "LFP_CELL_TABLES",
    "BatteryPack",
    "BatteryParameters",
    "CellTables",
    "ControllerParameters",
    "ConventionalPlant",
    "CurrentSurfaceFit",
    "Engine",
    "EngineParameters",
    "EquivalentCircuitPack",
    "GovernorParameters",
    "Isg",
    "IsgParameters",
    "OperatingLine",
    "PackState",
    "ParallelHybridPlant",
    "PlantState",
    "PowertrainConfig",
    "Shaft",
    "ShaftParameters",
    "first_order_lag_step",
    "load_powertrain_config",
    "rpm_to_rad_s",
    "shaft_speed_step",
]
