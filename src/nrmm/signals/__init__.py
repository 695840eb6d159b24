"""Layer 0: the measurement-table schema, readers and writers, resampling and error metrics.

A measurement table has one row per sample with ``time_s`` (s), ``current_A`` (A, positive
charging), ``voltage_V`` (V) and ``temperature_degC`` (°C), optionally ``ambient_degC`` (°C) and
``soc`` (0-1).

* ``REQUIRED_COLUMNS``: ``time_s`` (s), ``current_A`` (A), ``voltage_V`` (V), ``temperature_degC``
* ``OPTIONAL_COLUMNS``: ``ambient_degC`` (°C), ``soc`` (0-1)
* ``read_measurement``: a CSV or Parquet file -> validated table (SI units)
* ``write_parquet``: a table -> Parquet file
* ``validate_measurement``: check columns, units and a strictly increasing ``time_s``
* ``resample_uniform``: onto a uniform grid of ``dt_s`` (s), current averaged per interval
* ``select_segment``: rows with ``start_s <= time_s < stop_s`` (s)
* ``split_at_gaps``: contiguous records at time steps above ``max_gap_s`` (s)
* ``trim_rests``: pieces of a record with its long rests shortened (a pulse test's rests)
* ``error_metrics``: MSE (V²), NRMSE (1), max and mean absolute error (V) of a model
* ``nrmse``: normalised root-mean-square error (dimensionless)
* ``read_panasonic_mat``: a Panasonic 18650PF ``.mat`` record -> table
* ``c20_capacity_Ah``: capacity in Ah from a C/20 discharge record
* ``c20_ocv_branches``: the C/20 test's discharge and charge branches and their mean (the OCV)
* ``summarize``: duration (s), sampling (s), ranges, charge throughput (Ah)

>>> import numpy as np
>>> from nrmm.signals import error_metrics
>>> m = error_metrics(np.array([3.30, 3.31, 3.32]), np.array([3.30, 3.31, 3.33]))
>>> round(m["max_abs"], 6), round(m["mse"], 8)
(0.01, 3.333e-05)
"""

from nrmm.signals.io import read_measurement, write_parquet
from nrmm.signals.metrics import error_metrics, nrmse
from nrmm.signals.panasonic import c20_capacity_Ah, c20_ocv_branches, read_panasonic_mat
from nrmm.signals.resample import resample_uniform, select_segment
from nrmm.signals.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, validate_measurement
from nrmm.signals.summary import summarize
from nrmm.signals.timing import split_at_gaps, trim_rests

__all__ = [
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "c20_capacity_Ah",
    "c20_ocv_branches",
    "error_metrics",
    "nrmse",
    "read_measurement",
    "read_panasonic_mat",
    "resample_uniform",
    "select_segment",
    "split_at_gaps",
    "summarize",
    "trim_rests",
    "validate_measurement",
    "write_parquet",
]
