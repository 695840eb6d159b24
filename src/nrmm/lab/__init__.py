"""Layer 2: the virtual battery test bench.

A virtual LFP power cell (PyBaMM ``Prada2013`` made into the dissertation's Cell B), the
measurement procedure of section 3.1.1, the excitation and validation signals of chapter 3,
sensor effects, and cached named runs. Only this package imports PyBaMM, and only inside the
functions that run it, so importing :mod:`nrmm.lab` stays fast.

* ``LfpCellConfig``: the virtual cell: capacity (Ah), heat capacity (J/K), limits (V)
* ``VirtualCell``: a PyBaMM cell driven by current (A, positive charging) samples
* ``VoltageLimitError``: raised when the cell leaves its voltage window (V)
* ``Signal``: a current profile: ``current_A`` (A) at ``dt_s`` (s), start SoC
* ``step_profile``: current steps at C-rates (1/h) between two SoCs (0-1)
* ``random_excitation``: amplitude- and time-random current (A) for identification
* ``load_cycle``: a machine-like load current cycle (A)
* ``soc_validation``: validation profile over the SoC range (0-1)
* ``temperature_validation``: validation profile over chamber temperatures (°C)
* ``ProcedureConfig``: rest times (s), charge/discharge currents (A) of the procedure
* ``capacity_check``: the capacity test (Ah) of section 3.1.1
* ``measure``: a signal on the bench -> measurement table (s, A, V, °C)
* ``SensorModel``: sensor noise (A, V, K), offsets and quantisation
* ``run_signal``: a named signal at a temperature (°C), cached -> measurement table
* ``true_ocv``: the model's open-circuit voltage (V) at SoC (0-1)

>>> from nrmm.lab import LfpCellConfig, step_profile
>>> LfpCellConfig().capacity_Ah
4.4
>>> signal = step_profile(capacity_Ah=4.4)  # no PyBaMM run: the profile only
>>> signal.dt_s, signal.initial_soc, round(float(signal.current_A.max()), 6)  # s, 1, A (3 C)
(0.01, 0.9, 13.2)
"""

from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.excitation import (
    Signal,
    load_cycle,
    random_excitation,
    soc_validation,
    step_profile,
    temperature_validation,
)
from nrmm.lab.ocv import true_ocv
from nrmm.lab.procedure import ProcedureConfig, capacity_check, measure
from nrmm.lab.runs import run_signal
from nrmm.lab.sensors import SensorModel
from nrmm.lab.simulator import VirtualCell, VoltageLimitError

__all__ = [
    "LfpCellConfig",
    "ProcedureConfig",
    "SensorModel",
    "Signal",
    "VirtualCell",
    "VoltageLimitError",
    "capacity_check",
    "load_cycle",
    "measure",
    "random_excitation",
    "run_signal",
    "soc_validation",
    "step_profile",
    "temperature_validation",
    "true_ocv",
]
