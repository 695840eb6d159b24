"""The duty-cycle table: validation, reading and writing (CSV, Parquet).

Schema (docs/conventions.md): ``time_s, load_power_W`` and, where known, ``accelerator`` (0..1) and
``driving_speed_m_s`` (signed here: negative when reversing), one row per 0.01 s sample.
Generated operating sessions add the label columns ``cycle_type`` and ``cycle_index`` (training
data for load prediction and cycle detection); other columns are refused so that a misspelt
column never goes unnoticed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "COLUMN_HELP",
    "DUTY_CYCLE_COLUMNS",
    "LABEL_COLUMNS",
    "OPTIONAL_COLUMNS",
    "read_duty_cycle",
    "validate_duty_cycle",
    "write_duty_cycle",
]

DUTY_CYCLE_COLUMNS = ("time_s", "load_power_W")
OPTIONAL_COLUMNS = ("accelerator", "driving_speed_m_s")
LABEL_COLUMNS = ("cycle_type", "cycle_index")
DEFAULT_DT_S = 0.01
# what every column means, for ``--help`` and the docs (one text, one place)
COLUMN_HELP: dict[str, str] = {
    "time_s": "s, one row per 0.01 s (a log at another rate: nrmm cycles resample)",
    "load_power_W": (
        "W, the power the work functions (hydraulic pumps, drivetrain) take from the engine "
        "shaft; negative when they return power (regenerative braking)"
    ),
    "accelerator": (
        "0..1, the driver's pedal or throttle-dial position. It sets the speed of the "
        "conventional baseline only: its speed governor demands idle + accelerator x (high idle "
        "- idle), 800..2100 rpm in the shipped machine file ([governor]); the hybrid strategies "
        "choose the shaft speed themselves. Every fuel saving is measured against that "
        "baseline, so log the real position: a guessed constant moves the saving by several %. "
        "Required by --strategy conventional; also an input of --load-prediction"
    ),
    "driving_speed_m_s": (
        "m/s, signed (negative when reversing), 0 for a machine that does not travel; an input "
        "of --load-prediction, otherwise carried along"
    ),
    "cycle_type": "label of generated operating sessions: the work-cycle type of the row",
    "cycle_index": "label of generated operating sessions: the number of the work cycle",
}
_MAX_ABS_LOAD_W = 5e6  # a sanity bound that catches kW or mW files read as W


def validate_duty_cycle(
    table: pd.DataFrame, source: str = "duty cycle", dt_s: float = DEFAULT_DT_S
) -> pd.DataFrame:
    """Check a duty-cycle table and return it with float columns and a fresh index.

    Parameters
    ----------
    table : DataFrame
        Candidate table.
    source : str
        Name used in error messages (a file name).
    dt_s : float
        Required sampling period; a table at another rate is refused (resample explicitly).

    Raises
    ------
    ValueError
        Naming the source, the column and the problem.
    """
    if not isinstance(table, pd.DataFrame):
        raise TypeError(f"{source}: expected a pandas DataFrame, got {type(table).__name__}")
    missing = [c for c in DUTY_CYCLE_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(
            f"{source}: missing column(s) {missing}; expected {list(DUTY_CYCLE_COLUMNS)} "
            f"(+ optional {list(OPTIONAL_COLUMNS)}), got {list(table.columns)}"
        )
    known = set(DUTY_CYCLE_COLUMNS) | set(OPTIONAL_COLUMNS) | set(LABEL_COLUMNS)
    unknown = [c for c in table.columns if c not in known]
    if unknown:
        raise ValueError(
            f"{source}: unknown column(s) {unknown}; expected {list(DUTY_CYCLE_COLUMNS)} "
            f"+ optional {list(OPTIONAL_COLUMNS)} (labels {list(LABEL_COLUMNS)})"
        )
    if len(table) < 2:
        raise ValueError(f"{source}: expected at least 2 samples, got {len(table)}")
    out = table.reset_index(drop=True).copy()
    for column in (*DUTY_CYCLE_COLUMNS, *OPTIONAL_COLUMNS):
        if column not in out.columns:
            continue
        values = pd.to_numeric(out[column], errors="coerce")
        bad = values.isna() | ~np.isfinite(values.to_numpy(dtype=float, na_value=np.nan))
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise ValueError(
                f"{source}: column {column!r} row {row}: expected a finite number, "
                f"got {table[column].iloc[row]!r}"
            )
        out[column] = values.astype(float)
    time = out["time_s"].to_numpy()
    steps = np.diff(time)
    if np.any(np.abs(steps - dt_s) > 1e-6):
        row = int(np.flatnonzero(np.abs(steps - dt_s) > 1e-6)[0]) + 1
        raise ValueError(
            f"{source}: column 'time_s' row {row}: expected uniform steps of {dt_s} s, got a step "
            f"of {steps[row - 1]!r} s (resample explicitly before simulating)"
        )
    load = out["load_power_W"].to_numpy()
    if np.max(np.abs(load)) > _MAX_ABS_LOAD_W:
        raise ValueError(
            f"{source}: column 'load_power_W': expected watts (|P| <= {_MAX_ABS_LOAD_W:g} W), "
            f"got up to {np.max(np.abs(load)):g}"
        )
    if "accelerator" in out.columns:
        acc = out["accelerator"].to_numpy()
        if np.any((acc < 0) | (acc > 1)):
            row = int(np.flatnonzero((acc < 0) | (acc > 1))[0])
            raise ValueError(
                f"{source}: column 'accelerator' row {row}: expected an angle fraction in 0..1, "
                f"got {acc[row]!r}"
            )
    return out


def read_duty_cycle(path: str | Path, dt_s: float = DEFAULT_DT_S) -> pd.DataFrame:
    """Read a duty-cycle table from CSV or Parquet and validate it."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such duty-cycle file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            table = pd.read_csv(path)
        elif suffix in (".parquet", ".pq"):
            table = pd.read_parquet(path)
        else:
            raise ValueError(f"{path}: expected a .csv or .parquet duty-cycle file, got {suffix!r}")
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: cannot read the duty cycle ({exc})") from exc
    return validate_duty_cycle(table, source=str(path), dt_s=dt_s)


def write_duty_cycle(table: pd.DataFrame, path: str | Path) -> Path:
    """Validate and write a duty-cycle table (format from the suffix: .csv or .parquet)."""
    path = Path(path)
    table = validate_duty_cycle(table, source=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        table.to_csv(path, index=False, float_format="%.10g")
    elif suffix in (".parquet", ".pq"):
        table.to_parquet(path, index=False)
    else:
        raise ValueError(f"{path}: expected a .csv or .parquet file name, got {suffix!r}")
    return path
