"""Powertrain plant models: engine, ISG + inverter, battery pack, shaft (eq. 4.4-4.6), plants.

Parameters come from ``nrmm/config/wheel_loader.toml`` (Table 5.1) via
:func:`load_powertrain_config`; the engine and ISG maps are package data under ``nrmm/data``.
Speeds are rad/s, torques N·m, powers W, the battery current A (positive charging), SoC 0-1.

* ``PowertrainConfig``: all component parameters (Table 5.1), ``dt_s`` = 0.01 s
* ``load_powertrain_config``: a TOML file (or the shipped one) -> :class:`PowertrainConfig`
* ``ConventionalPlant``: engine + shaft at 10 ms: set-point torques (N·m) -> speed (rad/s)
* ``ParallelHybridPlant``: engine + ISG + pack + shaft at 10 ms (N·m, rad/s, A, V, °C)
* ``PlantState``: speed (rad/s), torques (N·m), SoC (0-1), temperatures (°C), V
* ``Engine``: fuel (g/s) and emission (g/s) maps, torque limits (N·m)
* ``Isg``: efficiency map, peak torque (N·m), DC power (W), temperature (°C)
* ``EquivalentCircuitPack``: the pack ``V = V_0 + R I`` (V, Ω, A), coulomb counting, thermal
* ``BatteryPack``: the pack protocol any pack model implements
* ``PackState``: SoC (0-1) and temperature (°C) of a pack
* ``OperatingLine``: the engine's optimal speed (rad/s) over power (W)
* ``rpm_to_rad_s``: rpm -> rad/s

>>> from nrmm.powertrain import ParallelHybridPlant, rpm_to_rad_s
>>> plant = ParallelHybridPlant()
>>> plant.dt_s, plant.config.battery.capacity_Ah  # s, Ah
(0.01, 8.8)
>>> round(float(plant.engine.fuel_rate_g_s(rpm_to_rad_s(1300), 400.0)), 2)  # g/s, 1300 rpm
3.65
"""

from nrmm.powertrain.engine import Engine
from nrmm.powertrain.isg import Isg
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.powertrain.pack import BatteryPack, EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import PowertrainConfig, load_powertrain_config, rpm_to_rad_s
from nrmm.powertrain.plants import ConventionalPlant, ParallelHybridPlant, PlantState

__all__ = [
    "BatteryPack",
    "ConventionalPlant",
    "Engine",
    "EquivalentCircuitPack",
    "Isg",
    "OperatingLine",
    "PackState",
    "ParallelHybridPlant",
    "PlantState",
    "PowertrainConfig",
    "load_powertrain_config",
    "rpm_to_rad_s",
]
