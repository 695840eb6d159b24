"""Readers and writers of measurement tables: CSV and Parquet, and a dispatcher by suffix.

Tester exports rarely use our column names: ``column_map`` renames theirs to ours
(``{"Test_Time(s)": "time_s", ...}``) and ``scale`` converts units on the way in
(``{"voltage_V": 1e-3}`` for a column logged in mV). Nothing is renamed or scaled implicitly.
Writing is atomic: a table is written to a temporary file beside the target and moved into
place, so a failed write never leaves a half-written file behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from nrmm.signals.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, validate_measurement

__all__ = [
    "atomic_write_parquet",
    "read_csv_table",
    "read_measurement",
    "read_parquet_table",
    "write_parquet",
]


def read_csv_table(
    path: str | os.PathLike[str],
    column_map: Mapping[str, str] | None = None,
    scale: Mapping[str, float] | None = None,
) -> pd.DataFrame:
    """Read a CSV measurement table, optionally renaming and scaling columns, and validate it."""
    path = Path(path)
    try:
        raw = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read as CSV ({err})") from None
    return _finish(raw, str(path), column_map, scale)


def read_parquet_table(
    path: str | os.PathLike[str],
    column_map: Mapping[str, str] | None = None,
    scale: Mapping[str, float] | None = None,
) -> pd.DataFrame:
    """Read a Parquet measurement table, optionally renaming and scaling columns; validate it."""
    path = Path(path)
    try:
        raw = pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: cannot be read as Parquet ({err})") from None
    return _finish(raw, str(path), column_map, scale)


def read_measurement(path: str | os.PathLike[str], **kwargs: object) -> pd.DataFrame:
    """Read any supported measurement file: ``.parquet``, ``.csv`` or Panasonic 18650PF ``.mat``.

    Keyword arguments go to the reader of that format (for ``.mat``:
    :func:`nrmm.signals.panasonic.read_panasonic_mat`).
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        return read_parquet_table(path, **kwargs)  # type: ignore[arg-type]
    if suffix == ".csv":
        return read_csv_table(path, **kwargs)  # type: ignore[arg-type]
    if suffix == ".mat":
        from nrmm.signals.panasonic import read_panasonic_mat

        return read_panasonic_mat(path, **kwargs)  # type: ignore[arg-type]
    raise ValueError(f"{path}: unsupported file type '{suffix}' (expected .parquet, .csv or .mat)")


def write_parquet(table: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Validate ``table`` and write it to ``path`` atomically; return the path."""
    path = Path(path)
    validate_measurement(table, source=str(path))
    atomic_write_parquet(table, path)
    return path


def atomic_write_parquet(table: pd.DataFrame, path: Path) -> None:
    """Write any DataFrame to ``path`` through a temporary file and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        table.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _finish(
    raw: pd.DataFrame,
    source: str,
    column_map: Mapping[str, str] | None,
    scale: Mapping[str, float] | None,
) -> pd.DataFrame:
    if column_map:
        unknown = [c for c in column_map if c not in raw.columns]
        if unknown:
            raise ValueError(
                f"{source}: column_map names column(s) {unknown} not in the file "
                f"(found {list(raw.columns)})"
            )
        raw = raw.rename(columns=dict(column_map))
    keep = [c for c in raw.columns if c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)]
    table = raw[keep].copy()
    for column, factor in (scale or {}).items():
        if column not in table.columns:
            raise ValueError(f"{source}: scale names column '{column}' not in the table")
        table[column] = table[column].astype(float) * float(factor)
    table.attrs["source"] = source
    return validate_measurement(table, source=source)
