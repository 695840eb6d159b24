"""Layer 2: the virtual battery test bench.

A virtual LFP power cell (PyBaMM ``Prada2013`` made into the dissertation's Cell B), the
measurement procedure of section 3.1.1, the excitation and validation signals of chapter 3,
sensor effects, and cached named runs. Only this package imports PyBaMM, and only inside the
functions that run it, so importing :mod:`nrmm.lab` stays fast.
"""

from nrmm.lab.cell import LfpCellConfig, draw_cell_variations
from nrmm.lab.excitation import (
    Signal,
    limitation_ratio,
    load_cycle,
    random_excitation,
    soc_validation,
    step_profile,
    temperature_validation,
)
from nrmm.lab.ocv import true_ocv
from nrmm.lab.procedure import CapacityCheck, ProcedureConfig, capacity_check, measure
from nrmm.lab.runs import RunCache, build_signal, cached_capacity_check, run_signal
from nrmm.lab.sensors import IDEAL_SENSORS, SensorModel
from nrmm.lab.simulator import VirtualCell, VoltageLimitError

__all__ = [
    "IDEAL_SENSORS",
    "CapacityCheck",
    "LfpCellConfig",
    "ProcedureConfig",
    "RunCache",
    "SensorModel",
    "Signal",
    "VirtualCell",
    "VoltageLimitError",
    "build_signal",
    "cached_capacity_check",
    "capacity_check",
    "draw_cell_variations",
    "limitation_ratio",
    "load_cycle",
    "measure",
    "random_excitation",
    "run_signal",
    "soc_validation",
    "step_profile",
    "temperature_validation",
    "true_ocv",
]
