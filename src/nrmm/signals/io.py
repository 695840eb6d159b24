"""Readers and writers of measurement tables: CSV and Parquet, and a dispatcher by suffix.

Tester exports rarely use our column names: ``column_map`` renames theirs to ours
(``{"Test_Time(s)": "time_s", ...}``) and ``scale`` converts units on the way in
(``{"voltage_V": 1e-3}`` for a column logged in mV). Nothing is renamed or scaled implicitly.
Writing is atomic: a table is written to a temporary file beside the target and moved into
place, so a failed write never leaves a half-written file behind.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import pandas as pd

from nrmm.signals.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, validate_measurement

__all__ = [
    "CURRENT_SIGNS",
    "atomic_file",
    "atomic_write_csv",
    "atomic_write_parquet",
    "atomic_write_text",
    "check_csv_complete",
    "read_csv_table",
    "read_measurement",
    "read_parquet_table",
    "write_parquet",
]


CURRENT_SIGNS = ("charge-positive", "discharge-positive")


def read_csv_table(
    path: str | os.PathLike[str],
    column_map: Mapping[str, str] | None = None,
    scale: Mapping[str, float] | None = None,
    current_sign: str = "charge-positive",
) -> pd.DataFrame:
    """Read a CSV measurement table, optionally renaming and scaling columns, and validate it.

    The separator (``,``, ``;`` or tab) is taken from the header line; with ``;`` or tab and
    decimal commas in the first data line the decimal separator is ``,`` (European exports).
    The text is read as UTF-8 (a byte-order mark is skipped), else as Windows-1252, the two
    encodings tester software writes. ``current_sign="discharge-positive"`` negates the current
    (after ``scale``) for testers that count discharge positive.
    """
    path = Path(path)
    raw = _read_csv_raw(path)
    return _finish(raw, str(path), column_map, scale, current_sign)


def read_parquet_table(
    path: str | os.PathLike[str],
    column_map: Mapping[str, str] | None = None,
    scale: Mapping[str, float] | None = None,
    current_sign: str = "charge-positive",
) -> pd.DataFrame:
    """Read a Parquet measurement table, optionally renaming and scaling columns; validate it."""
    path = Path(path)
    try:
        raw = pd.read_parquet(path)
    except (OSError, ValueError) as err:
        raise ValueError(
            f"{path}: cannot be read as Parquet ({err}); expected a Parquet table"
        ) from None
    return _finish(raw, str(path), column_map, scale, current_sign)


def check_csv_complete(path: str | os.PathLike[str], sep: str = ",") -> None:
    """Refuse a CSV file whose last line has fewer fields than its header: a file cut off
    while it was written or copied (pandas would fill the missing fields with NaN)."""
    path = Path(path)
    with path.open("rb") as handle:
        header = handle.readline()
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        handle.seek(max(0, size - 4096))
        tail = handle.read().rstrip(b"\r\n").rsplit(b"\n", 1)[-1]
    if size and not _ends_with_newline(path, size):
        raise ValueError(
            f"{path}: the last line has no line break, the file looks cut off; expected a "
            "complete CSV file (if it is complete, end it with a line break)"
        )
    if not tail or tail == header.rstrip(b"\r\n"):
        return
    separator = sep.encode()
    expected, found = header.count(separator), tail.count(separator)
    if found < expected:
        raise ValueError(
            f"{path}: the last line has {found + 1} field(s), the header {expected + 1}; "
            "expected a complete file (it looks cut off)"
        )


def _ends_with_newline(path: Path, size: int) -> bool:
    with path.open("rb") as handle:
        handle.seek(size - 1)
        return handle.read(1) in (b"\n", b"\r")


def _read_csv_raw(path: Path) -> pd.DataFrame:
    head = path.read_bytes()[:65536]
    if not head.strip():
        raise ValueError(f"{path}: the file is empty; expected a CSV table with a header line")
    if b"\x00" in head:
        raise ValueError(f"{path}: binary data (NUL bytes); expected a CSV text table")
    encoding = "utf-8-sig"
    try:
        head.decode(encoding)
    except UnicodeDecodeError as err:
        if err.start < len(head) - 4:  # not merely a character cut at the sample's end
            encoding = "cp1252"
    lines = head.decode(encoding, errors="replace").splitlines()
    sep = max((",", ";", "\t"), key=lines[0].count)
    decimal = "," if sep != "," and len(lines) > 1 and re.search(r"\d,\d", lines[1]) else "."
    check_csv_complete(path, sep)
    try:
        return pd.read_csv(path, sep=sep, decimal=decimal, encoding=encoding)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        message = " ".join(str(err).split())
        raise ValueError(
            f"{path}: cannot be read as CSV ({message}); expected a CSV table"
        ) from None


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
    """Write any DataFrame to ``path`` as Parquet, atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        table.to_parquet(tmp, index=False)


def atomic_write_csv(table: pd.DataFrame, path: Path) -> None:
    """Write any DataFrame to ``path`` as CSV, atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        table.to_csv(tmp, index=False)


def atomic_write_text(text: str, path: Path) -> None:
    """Write UTF-8 text to ``path``, atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


@contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path``, moved onto ``path`` when the block succeeds.

    A failed or interrupted write leaves ``path`` as it was and no temporary file behind. The
    file gets the permissions of a normally created one (``0o666`` less the umask), not the
    ``0o600`` of :func:`tempfile.mkstemp`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary name keeps the target's suffix: writers that choose the format by it work
    fd, name = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent
    )
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _umask() -> int:
    # the umask can only be read by setting it; set it straight back
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _finish(
    raw: pd.DataFrame,
    source: str,
    column_map: Mapping[str, str] | None,
    scale: Mapping[str, float] | None,
    current_sign: str = "charge-positive",
) -> pd.DataFrame:
    if current_sign not in CURRENT_SIGNS:
        raise ValueError(
            f"current_sign: expected one of {list(CURRENT_SIGNS)}, got {current_sign!r}"
        )
    found = [str(c) for c in raw.columns]
    if column_map:
        unknown = [c for c in column_map if c not in raw.columns]
        if unknown:
            raise ValueError(
                f"{source}: column_map names column(s) {unknown} not in the file (found {found})"
            )
        raw = raw.rename(columns=dict(column_map))
    missing = [c for c in REQUIRED_COLUMNS if c not in raw.columns]
    if missing:
        raise ValueError(
            f"{source}: missing column(s) {missing} (found {found}); a measurement table needs "
            f"{list(REQUIRED_COLUMNS)}: name the file's columns with --columns "
            "time_s=...,current_A=...,voltage_V=...,temperature_degC=... (column_map)"
        )
    keep = [c for c in raw.columns if c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)]
    table = raw[keep].copy()
    for column, factor in (scale or {}).items():
        if column not in table.columns:
            raise ValueError(
                f"{source}: scale names column '{column}' not in the table "
                f"(columns after the map: {list(table.columns)})"
            )
        table[column] = _numeric(table, column, source) * float(factor)
    if current_sign == "discharge-positive":
        table["current_A"] = -_numeric(table, "current_A", source)
    table.attrs["source"] = source
    return validate_measurement(table, source=source)


def _numeric(table: pd.DataFrame, column: str, source: str) -> pd.Series:
    try:
        return table[column].astype(float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: column '{column}' is not numeric ({err})") from None
