"""Measurement files on the command line: tester exports, unit and sign options, start SoC.

``battery identify / validate / estimate`` and ``data check`` share these options:

* ``--columns ours=theirs,...`` names the file's columns (``time_s=Test_Time(s),
  current_A=Current(A),voltage_V=Voltage(V),temperature_degC=Temperature(C)_1``);
* ``--scale ours=FACTOR|UNIT,...`` converts units on the way in (``current_A=1e-3`` or
  ``current_A=mA``; a unit must belong to the column's quantity);
* ``--current-sign discharge-positive`` for testers that count discharge positive (nrmm:
  positive charges);
* ``--soc-start X``: the reference SoC at the first sample of a table without a ``soc``
  column (not the estimator's guess ``estimate --initial-soc``);
* ``--accept-implausible``: use data the plausibility checks
  (:mod:`nrmm.signals.plausibility`) reject, recording the findings as warnings.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from nrmm.cli.errors import CliError
from nrmm.signals.io import CURRENT_SIGNS
from nrmm.signals.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS

__all__ = [
    "MeasurementOptions",
    "add_measurement_options",
    "explain_model_error",
    "parse_columns",
    "parse_scale",
    "read_table",
    "table_findings",
]

_COLUMNS = (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)
# unit names per column: the factor to our SI unit (temperatures have offsets, not factors)
_UNITS = {
    "current_A": {"A": 1.0, "mA": 1e-3, "kA": 1e3},
    "voltage_V": {"V": 1.0, "mV": 1e-3, "kV": 1e3},
    "time_s": {"s": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0},
    "soc": {"%": 1e-2},
}


@dataclass(frozen=True)
class MeasurementOptions:
    """The parsed input options of one command."""

    column_map: dict[str, str] = field(default_factory=dict)  # theirs -> ours
    scale: dict[str, float] = field(default_factory=dict)
    current_sign: str = "charge-positive"
    soc_start: float | str | None = None  # a fraction, or "rest": from the rest voltage
    accept_implausible: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> MeasurementOptions:
        soc_start = getattr(args, "soc_start", None)
        if isinstance(soc_start, float) and not 0.0 <= soc_start <= 1.0:
            raise CliError("--soc-start", f"{soc_start:g}", "expected a fraction in [0, 1]")
        return cls(
            parse_columns(getattr(args, "columns", None)),
            parse_scale(getattr(args, "scale", None)),
            getattr(args, "current_sign", "charge-positive"),
            soc_start,
            bool(getattr(args, "accept_implausible", False)),
        )

    @property
    def converts(self) -> bool:
        return bool(self.column_map or self.scale or self.current_sign != "charge-positive")


def add_measurement_options(parser: argparse.ArgumentParser, soc_start: bool = True) -> None:
    """Add the tester-export options (see the module docstring) to ``parser``."""
    group = parser.add_argument_group("tester exports (CSV/Parquet)")
    group.add_argument(
        "--columns",
        default=None,
        metavar="OURS=THEIRS,...",
        help="name the file's columns, e.g. time_s=Test_Time(s),current_A=Current(A),"
        "voltage_V=Voltage(V),temperature_degC=Temperature(C)_1",
    )
    group.add_argument(
        "--scale",
        default=None,
        metavar="COLUMN=FACTOR,...",
        help="unit conversion after --columns, a factor or a unit: current_A=1e-3 or "
        "current_A=mA, voltage_V=mV, soc=%%",
    )
    group.add_argument(
        "--current-sign",
        choices=CURRENT_SIGNS,
        default="charge-positive",
        help="sign convention of the file's current (nrmm: positive charges)",
    )
    if soc_start:
        group.add_argument(
            "--soc-start",
            type=_soc_start,
            default=None,
            help="reference SoC (0..1) at the first sample of a table without a 'soc' column, "
            "or 'rest' (validate, estimate): from the rest voltage the file begins with, on "
            "the model's OCV",
        )
    parser.add_argument(
        "--accept-implausible",
        action="store_true",
        help="use data the plausibility checks reject; the findings are recorded as warnings",
    )


def _soc_start(text: str) -> float | str:
    if text == "rest":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"'{text}' is neither a fraction 0..1 nor 'rest'"
        ) from None


def parse_columns(text: str | None) -> dict[str, str]:
    """``ours=theirs,...`` -> the reader's ``{theirs: ours}``."""
    if not text:
        return {}
    mapping: dict[str, str] = {}
    for item in _items(text, "--columns"):
        ours, _, theirs = item.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if ours not in _COLUMNS:
            raise CliError(
                "--columns",
                f"unknown column '{ours}' in '{item}'",
                f"expected one of {list(_COLUMNS)}",
            )
        if ours in mapping.values():
            raise CliError("--columns", f"column '{ours}' given twice", "expected each once")
        if not theirs:
            raise CliError("--columns", f"no file column for '{ours}'", f"expected {ours}=NAME")
        mapping[theirs] = ours
    return mapping


def parse_scale(text: str | None) -> dict[str, float]:
    """``column=factor|unit,...`` -> ``{column: factor}``."""
    if not text:
        return {}
    scale: dict[str, float] = {}
    for item in _items(text, "--scale"):
        column, _, value = (s.strip() for s in item.partition("="))
        if column not in _COLUMNS:
            raise CliError(
                "--scale",
                f"unknown column '{column}' in '{item}'",
                f"expected one of {list(_COLUMNS)}",
            )
        scale[column] = _factor(column, value)
    return scale


def _items(text: str, option: str) -> list[str]:
    items = [s for s in (p.strip() for p in text.split(",")) if s]
    bad = [s for s in items if "=" not in s]
    if bad:
        raise CliError(
            option, f"'{bad[0]}' has no '='", "expected COLUMN=VALUE items separated by ','"
        )
    return items


def _factor(column: str, value: str) -> float:
    units = _UNITS.get(column, {})
    if value in units:
        return units[value]
    try:
        factor = float(value)
    except ValueError:
        known = [u for table in _UNITS.values() for u in table]
        quantity = f"one of {list(units)} or a number" if units else "a number (a factor)"
        problem = (
            f"'{value}' is not a unit of {column}"
            if value in known or column in ("temperature_degC", "ambient_degC")
            else f"'{value}' is neither a number nor a unit"
        )
        hint = "; temperatures need an offset, convert kelvin first" if "degC" in column else ""
        raise CliError(
            "--scale", f"{column}={value}: {problem}{hint}", f"expected {quantity}"
        ) from None
    if not math.isfinite(factor) or factor == 0.0:
        raise CliError("--scale", f"{column}={value}", "expected a finite, non-zero factor")
    return factor


def read_table(
    path: str | Path,
    options: MeasurementOptions,
    capacity_Ah: float | None,
    model: Any = None,
) -> Any:
    """Read one measurement file with the options; set ``attrs['soc_start']`` from them
    (``--soc-start rest``: from the rest voltage the file begins with, on ``model``)."""
    from nrmm.signals import read_measurement

    path = Path(path)
    is_mat = path.suffix.lower() == ".mat"
    if is_mat and options.converts:
        raise CliError(
            str(path),
            "--columns/--scale/--current-sign apply to CSV and Parquet exports",
            "expected them without a Panasonic .mat file",
        )
    kwargs: dict[str, Any] = {}
    from_rest = options.soc_start == "rest"
    if from_rest and model is None:
        raise CliError(
            "--soc-start rest",
            "needs a model to read the SoC from the rest voltage",
            "expected a number here (battery validate and estimate take 'rest')",
        )
    if is_mat:
        if capacity_Ah:
            kwargs["capacity_Ah"] = capacity_Ah
        if isinstance(options.soc_start, float):
            kwargs["soc_start"] = options.soc_start
    elif options.converts:
        kwargs = {
            "column_map": options.column_map,
            "scale": options.scale,
            "current_sign": options.current_sign,
        }
    table = read_measurement(path, **kwargs)
    if capacity_Ah is not None:
        table.attrs["capacity_Ah"] = float(capacity_Ah)
    if from_rest:
        from nrmm.cli.rest_soc import soc_from_rest

        start = soc_from_rest(table, model, str(path))
        if "soc" in table.columns:  # a .mat file's soc counted from 1: shift it to the rest SoC
            table["soc"] = table["soc"] - table["soc"].iloc[0] + start
        table.attrs["soc_start"] = start
        table.attrs["soc_start_from"] = "rest voltage"
    elif options.soc_start is not None and not is_mat:
        if "soc" in table.columns:
            raise CliError(
                "--soc-start",
                f"{path} has a 'soc' column (its first value {table['soc'].iloc[0]:g})",
                "expected --soc-start only for tables without one",
            )
        table.attrs["soc_start"] = options.soc_start
    return table


def table_findings(table: pd.DataFrame, source: str, capacity_Ah: float | None) -> list[str]:
    """Plausibility findings for a measurement table (current limit, counted SoC)."""
    from nrmm.signals.plausibility import (
        counted_soc_findings,
        current_findings,
        current_sign_findings,
    )

    current = table["current_A"].to_numpy(float)
    findings = current_sign_findings(current, table["voltage_V"].to_numpy(float), source)
    if capacity_Ah is None or not capacity_Ah > 0:
        return findings
    findings += current_findings(current, capacity_Ah, source)
    start = table["soc"].iloc[0] if "soc" in table.columns else table.attrs.get("soc_start")
    if start is not None:
        t = table["time_s"].to_numpy(float)
        findings += counted_soc_findings(t, current, capacity_Ah, float(start), source)
    return findings


def explain_model_error(exc: Exception, source: str = "") -> Exception:
    """The model code's messages about missing information, with the option that gives it."""
    text = str(exc)
    if "start SoC is unknown" in text:
        return CliError(
            text.split(":")[0],
            "the start SoC is unknown (no 'soc' column)",
            "pass --soc-start X, the reference SoC (0..1) at the first sample",
        )
    if "capacity_Ah: not given" in text and "--capacity-Ah" not in text:
        return CliError(
            "capacity_Ah",
            f"not given and {source or 'no table'} states none",
            "pass --capacity-Ah (the cell's capacity in Ah)",
        )
    return exc
