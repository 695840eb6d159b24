"""Layer 1: data-based battery cell models, their design of experiments and SoC estimation.

Sub-packages (each module one concept):

* :mod:`nrmm.battery.models` — local model networks built by LOLIMOT (eq. 2.1-2.7), the cell
  model fitted from measurement tables, R_int / V0 lookup tables (section 2.4), the 2-RC
  baseline ``ecm2rc``, the thermal model (eq. 2.24), module models Σ1..Σ4 (eq. 2.25-2.30) and
  versioned JSON model files;
* :mod:`nrmm.battery.doe` — optimal model-based design of experiments (section 2.3,
  eq. 2.9-2.23);
* :mod:`nrmm.battery.estimation` — the LMN fuzzy observer (eq. 2.34-2.46), the EKF on ``ecm2rc``,
  coulomb counting (eq. 2.32-2.33) and estimator runs over the records of a file.

Tables are measurement tables of :mod:`nrmm.signals`: ``time_s`` (s), ``current_A`` (A,
positive charging), ``voltage_V`` (V), ``temperature_degC`` (°C); SoC is 0-1.

* ``LmnCellModel``: the LMN cell model: fit on tables, simulate terminal voltage (V)
* ``GAMMA5``: the structure of Table 3.2 (partitions SoC, hysteresis, T in °C)
* ``PANASONIC_18650PF``: the structure chosen for the Panasonic 18650PF data
* ``get_structure``: a structure by name (``"gamma1"`` .. ``"gamma5"``, ...)
* ``Ecm2RcModel``: the 2-RC equivalent circuit baseline (V, Ω, F)
* ``prepare_records``: tables -> model inputs (counted SoC 0-1, relaxation current A)
* ``save_model``: a fitted model -> versioned JSON file
* ``load_model``: a JSON model file -> model
* ``FuzzySocObserver``: the LMN fuzzy SoC observer (eq. 2.34-2.46): SoC (0-1) per sample
* ``EkfSocEstimator``: the extended Kalman filter on the 2-RC model: SoC (0-1)
* ``CoulombCounter``: coulomb counting (eq. 2.33) with capacity in Ah
* ``SocEstimator``: the estimator protocol: ``reset(soc0)``, ``step(current_A, voltage_V,
  temperature_degC, dt_s)`` -> SoC (0-1), its standard deviation, flags; ``estimate(table,
  soc_init)``
* ``estimate_records``: run an estimator over the records of a table
* ``soc_errors``: SoC errors (1): RMSE, max, convergence time into a band (s)
* ``DOptimalDesign``: D-optimal excitation current (A) under bounds (eq. 2.23)

Coulomb counting: 1 A discharged for one hour takes a 2 Ah cell from SoC 0.9 to 0.4:

>>> import numpy as np, pandas as pd
>>> from nrmm.battery import CoulombCounter
>>> t = np.arange(0.0, 3601.0)  # s
>>> table = pd.DataFrame({"time_s": t, "current_A": np.full(t.size, -1.0)})
>>> est = CoulombCounter(capacity_Ah=2.0).estimate(table, soc_init=0.9)
>>> round(float(est.soc[-1]), 9)
0.4
>>> from nrmm.battery import GAMMA5
>>> tuple(p.column for p in GAMMA5.partitions)
('soc_counted', 'hyst', 'temperature_degC')
"""

from nrmm.battery.doe.optimizer import DOptimalDesign
from nrmm.battery.estimation.base import SocEstimator
from nrmm.battery.estimation.coulomb import CoulombCounter
from nrmm.battery.estimation.ekf import EkfSocEstimator
from nrmm.battery.estimation.fuzzy import FuzzySocObserver
from nrmm.battery.estimation.runs import estimate_records, soc_errors
from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.io import load_model, save_model
from nrmm.battery.models.structures import GAMMA5, PANASONIC_18650PF, get_structure

__all__ = [
    "GAMMA5",
    "PANASONIC_18650PF",
    "CoulombCounter",
    "DOptimalDesign",
    "Ecm2RcModel",
    "EkfSocEstimator",
    "FuzzySocObserver",
    "LmnCellModel",
    "SocEstimator",
    "estimate_records",
    "get_structure",
    "load_model",
    "prepare_records",
    "save_model",
    "soc_errors",
]
