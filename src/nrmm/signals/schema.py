"""The measurement-table schema and its one validation function.

A measurement table is a :class:`pandas.DataFrame` with one row per sample and the columns
``time_s, current_A, voltage_V, temperature_degC`` and, where known, ``ambient_degC`` and
``soc`` (reference state of charge, 0..1). Current is positive when it charges the cell.
Every reader and every consumer calls :func:`validate_measurement`, so a table that passes
it is usable everywhere in nrmm.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pandas as pd

__all__ = [
    "OPTIONAL_COLUMNS",
    "PLAUSIBLE_RANGES",
    "REQUIRED_COLUMNS",
    "Range",
    "validate_measurement",
]

REQUIRED_COLUMNS = ("time_s", "current_A", "voltage_V", "temperature_degC")
OPTIONAL_COLUMNS = ("ambient_degC", "soc")


@dataclass(frozen=True)
class Range:
    """A physically plausible closed range and the unit slip that leaving it usually means."""

    low: float
    high: float
    hint: str


# Wide enough for a single cell (2..4.5 V, ±250 A) and a 192S module (≈ 700 V, ±250 A);
# narrow enough that a column logged in mV, mA, K or % is caught.
PLAUSIBLE_RANGES: Mapping[str, Range] = MappingProxyType(
    {
        "voltage_V": Range(
            0.0, 1000.0, "volts expected: a column in mV reads about 1000x too high"
        ),
        "current_A": Range(
            -2000.0, 2000.0, "amperes expected: a column in mA reads 1000x too high"
        ),
        "temperature_degC": Range(
            -60.0, 150.0, "degrees Celsius expected: kelvin reads about +273"
        ),
        "ambient_degC": Range(-60.0, 150.0, "degrees Celsius expected: kelvin reads about +273"),
        "soc": Range(
            -0.25,
            1.25,
            "a fraction 0..1 expected (a column in % reads 100x too high; "
            "a wrong start SoC or capacity drifts out)",
        ),
    }
)


def validate_measurement(table: pd.DataFrame, source: str = "<table>") -> pd.DataFrame:
    """Check ``table`` against the schema and return it unchanged.

    Parameters
    ----------
    table
        Candidate measurement table.
    source
        Where the table came from (a file name), used in every error message.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame.
    ValueError
        Naming the source, the column, the first bad row and what was expected, when a
        required column is missing, a value is not finite, time does not increase strictly,
        or a value lies outside its plausible range (:data:`PLAUSIBLE_RANGES`).
    """
    if not isinstance(table, pd.DataFrame):
        raise TypeError(f"{source}: expected a pandas DataFrame, got {type(table).__name__}")
    missing = [c for c in REQUIRED_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(
            f"{source}: missing column(s) {missing}; a measurement table needs "
            f"{list(REQUIRED_COLUMNS)} (found {list(table.columns)})"
        )
    if len(table) < 2:
        raise ValueError(f"{source}: expected at least 2 samples, got {len(table)}")
    present = [c for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if c in table.columns]
    for column in present:
        _check_finite(table, column, source)
    _check_time(table, source)
    for column in present:
        if column in PLAUSIBLE_RANGES:
            _check_range(table, column, PLAUSIBLE_RANGES[column], source)
    return table


def _column_values(table: pd.DataFrame, column: str, source: str) -> np.ndarray:
    try:
        return table[column].to_numpy(dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: column '{column}' is not numeric ({err})") from None


def _check_finite(table: pd.DataFrame, column: str, source: str) -> None:
    values = _column_values(table, column, source)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"{source}: column '{column}' row {row}: expected a finite number, got {values[row]} "
            f"({bad.size} non-finite value(s) in all)"
        )


def _check_time(table: pd.DataFrame, source: str) -> None:
    time_s = _column_values(table, "time_s", source)
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        row = int(bad[0]) + 1
        raise ValueError(
            f"{source}: column 'time_s' row {row}: expected strictly increasing time, got "
            f"{time_s[row]} after {time_s[row - 1]} ({bad.size} such step(s))"
        )


def _check_range(table: pd.DataFrame, column: str, rng: Range, source: str) -> None:
    values = _column_values(table, column, source)
    bad = np.flatnonzero((values < rng.low) | (values > rng.high))
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"{source}: column '{column}' row {row}: value {values[row]:g} outside the plausible "
            f"range [{rng.low:g}, {rng.high:g}]; {rng.hint}"
        )
