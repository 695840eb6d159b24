"""Layer 0: the measurement-table schema, readers and writers, resampling and error metrics."""

from nrmm.signals.io import read_csv_table, read_measurement, read_parquet_table, write_parquet
from nrmm.signals.metrics import error_metrics, max_abs_error, mean_abs_error, mse, nrmse
from nrmm.signals.panasonic import c20_capacity_Ah, read_panasonic_mat
from nrmm.signals.resample import resample_uniform, select_segment
from nrmm.signals.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, validate_measurement
from nrmm.signals.summary import summarize
from nrmm.signals.timing import estimate_response_lag, sampling_summary, split_at_gaps

__all__ = [
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "c20_capacity_Ah",
    "error_metrics",
    "estimate_response_lag",
    "max_abs_error",
    "mean_abs_error",
    "mse",
    "nrmse",
    "read_csv_table",
    "read_measurement",
    "read_panasonic_mat",
    "read_parquet_table",
    "resample_uniform",
    "sampling_summary",
    "select_segment",
    "split_at_gaps",
    "summarize",
    "validate_measurement",
    "write_parquet",
]
