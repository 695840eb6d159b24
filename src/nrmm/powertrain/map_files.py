"""Map files of a machine: the CSV schemas, where a file reference points, and the checks.

A machine file names its maps by reference: ``"nrmm:engine/cat3126e_maps.csv"`` is a file
shipped in the package (``nrmm/data/...``), any other string a path, relative to the machine
file's folder. Every map is a CSV table with a header row, one row per point, SI units:

============================  ==============================================================
schema (machine-file key)     columns
============================  ==============================================================
``engine.maps_file``          ``speed_rad_s, torque_Nm, fuel_g_s, hc_g_s, co_g_s, nox_g_s``:
                              the engine's flows on a full speed × torque grid (every pair
                              once; bilinear interpolation, edge values held outside)
``engine.limits_file``        ``speed_rad_s, max_torque_Nm, closed_throttle_torque_Nm``: the
                              full-load curve and the motoring (closed-throttle, negative)
                              torque over speed
``engine.soot_maps_file``     ``speed_rad_s, torque_Nm, fuel_g_s, pm_g_s``: a map with
                              particulate mass, used as a PM index in normalised coordinates
``engine.soot_limits_file``   ``speed_rad_s, max_torque_Nm``: that map's full-load curve
``isg.efficiency_file``       ``speed_rad_s, torque_Nm, efficiency``: motor + inverter
                              efficiency in (0, 1] on a full grid, torque of both signs
``isg.limits_file``           ``speed_rad_s, peak_torque_Nm``: the peak torque over speed
``battery.cell_ocv_file``     ``soc, ocv_V``: one cell's open-circuit voltage, SoC 0..1
``battery.cell_resistance_    ``soc, temperature_degC, resistance_ohm``: one cell's internal
file``                        resistance on a full SoC × temperature grid
============================  ==============================================================

The engine and ISG maps are the *source* maps: the machine file's ratings scale them
(``nrmm.powertrain.engine``, ``nrmm.powertrain.isg``). Speeds are increasing, values finite.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "MAP_SCHEMAS",
    "PACKAGE_PREFIX",
    "MapSchema",
    "cell_table_frames",
    "cell_tables_of",
    "check_map_files",
    "read_map_file",
    "resolve_reference",
    "write_cell_table_files",
]

PACKAGE_PREFIX = "nrmm:"


@dataclass(frozen=True)
class MapSchema:
    """Columns of one kind of map file; ``grid`` names the two axes of a full grid."""

    columns: tuple[str, ...]
    what: str
    grid: tuple[str, str] | None = None


MAP_SCHEMAS: dict[str, MapSchema] = {
    "engine.maps_file": MapSchema(
        ("speed_rad_s", "torque_Nm", "fuel_g_s", "hc_g_s", "co_g_s", "nox_g_s"),
        "the engine's fuel and emission map",
        ("speed_rad_s", "torque_Nm"),
    ),
    "engine.limits_file": MapSchema(
        ("speed_rad_s", "max_torque_Nm", "closed_throttle_torque_Nm"),
        "the engine's full-load curve and motoring torque",
    ),
    "engine.soot_maps_file": MapSchema(
        ("speed_rad_s", "torque_Nm", "fuel_g_s", "pm_g_s"),
        "the particulate (PM) map",
        ("speed_rad_s", "torque_Nm"),
    ),
    "engine.soot_limits_file": MapSchema(
        ("speed_rad_s", "max_torque_Nm"), "the full-load curve of the PM map"
    ),
    "isg.efficiency_file": MapSchema(
        ("speed_rad_s", "torque_Nm", "efficiency"),
        "the ISG + inverter efficiency map",
        ("speed_rad_s", "torque_Nm"),
    ),
    "isg.limits_file": MapSchema(("speed_rad_s", "peak_torque_Nm"), "the ISG's peak torque"),
    "battery.cell_ocv_file": MapSchema(("soc", "ocv_V"), "the cell's open-circuit voltage"),
    "battery.cell_resistance_file": MapSchema(
        ("soc", "temperature_degC", "resistance_ohm"),
        "the cell's internal resistance",
        ("soc", "temperature_degC"),
    ),
}


def resolve_reference(value: str, base_dir: Path | None) -> str:
    """A file reference as stored in the parameters: ``nrmm:...`` kept, a relative path made
    absolute against ``base_dir`` (the machine file's folder), an empty string kept."""
    if not value or value.startswith(PACKAGE_PREFIX):
        return value
    path = Path(value).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    return str(path)


def _read_csv(reference: str, field: str) -> pd.DataFrame:
    if reference.startswith(PACKAGE_PREFIX):
        resource = resources.files("nrmm") / "data" / reference.removeprefix(PACKAGE_PREFIX)
        with resources.as_file(resource) as path:
            if not path.is_file():
                raise ValueError(f"{field} {reference!r}: no such file in the package data")
            return pd.read_csv(path)
    path = Path(reference)
    if not path.is_file():
        raise ValueError(f"{field} {reference!r}: no such file; expected a CSV map file")
    try:
        return pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise ValueError(f"{field} {reference!r}: not a CSV table ({err})") from None


def read_map_file(reference: str, field: str) -> pd.DataFrame:
    """Read and check the map file of machine-file key ``field`` (e.g. ``engine.limits_file``).

    Raises ValueError naming the key and the file: a missing column (say the full-load curve
    ``max_torque_Nm``), non-numeric or non-finite values, a speed axis that does not increase,
    a grid with holes.
    """
    schema = MAP_SCHEMAS[field]
    table = _read_csv(reference, field)
    missing = [c for c in schema.columns if c not in table.columns]
    if missing:
        raise ValueError(
            f"{field} {reference!r}: missing column(s) {missing} ({schema.what}); expected "
            f"columns {list(schema.columns)}, got {list(table.columns)}"
        )
    if len(table) < 2:
        raise ValueError(f"{field} {reference!r}: expected at least 2 rows, got {len(table)}")
    for column in schema.columns:
        values = pd.to_numeric(table[column], errors="coerce").to_numpy(float)
        if not np.isfinite(values).all():
            raise ValueError(f"{field} {reference!r}: column {column!r} has non-numeric values")
    if schema.grid is None:
        axis = table[schema.columns[0]].to_numpy(float)
        if not np.all(np.diff(axis) > 0):
            raise ValueError(
                f"{field} {reference!r}: column {schema.columns[0]!r} must increase strictly"
            )
    else:
        x, y = schema.grid
        counts = table.groupby([x, y]).size()
        n_x, n_y = table[x].nunique(), table[y].nunique()
        if counts.max() > 1 or len(counts) != n_x * n_y:
            raise ValueError(
                f"{field} {reference!r}: expected every ({x}, {y}) pair of the {n_x} x {n_y} "
                f"grid exactly once, got {len(table)} rows"
            )
    return table


def check_map_files(config: Any) -> None:
    """Read every map file a :class:`~nrmm.powertrain.parameters.PowertrainConfig` names and
    check it against its schema, and the cell tables against the pack's limits."""
    for field in MAP_SCHEMAS:
        section, key = field.split(".")
        reference = getattr(getattr(config, section), key)
        if reference:
            read_map_file(reference, field)
    cell = cell_tables_of(config.battery)
    _check_pack_voltage(config, cell)


def _check_pack_voltage(config: Any, cell: Any) -> None:
    """The pack's OCV over the SoC window must lie inside the pack's voltage window."""
    b = config.battery
    soc = np.linspace(b.soc_min, b.soc_max, 25)
    ocv = b.n_series * np.interp(soc, np.asarray(cell.soc), np.asarray(cell.ocv_V))
    if ocv.min() < b.voltage_min_V or ocv.max() > b.voltage_max_V:
        raise ValueError(
            f"battery.voltage_min_V/voltage_max_V: the pack's open-circuit voltage over the SoC "
            f"window ({ocv.min():.1f}..{ocv.max():.1f} V for {b.n_series} cells in series) leaves "
            f"the voltage window {b.voltage_min_V:.1f}..{b.voltage_max_V:.1f} V"
        )


def cell_tables_of(battery: Any) -> Any:
    """The pack's cell tables as the controllers read them: from ``cell_ocv_file`` and
    ``cell_resistance_file``, or the default LFP tables
    (:data:`nrmm.powertrain.pack.LFP_CELL_TABLES`) when both are empty; with ``pack_model =
    "lmn"`` the V0/R tables extracted from the cell model file
    (:func:`nrmm.powertrain.lmn_pack.pack_controller_tables`: the chord at the current limit);
    either way the pack's connection resistance folded in
    (:meth:`~nrmm.powertrain.pack.CellTables.with_connection_resistance`)."""
    if getattr(battery, "pack_model", "ecm") == "lmn":
        from nrmm.powertrain.lmn_pack import cell_model_of, pack_controller_tables

        return pack_controller_tables(
            cell_model_of(battery), battery, battery.connection_resistance_ohm
        )
    cell = _ecm_cell_tables(battery)
    return cell.with_connection_resistance(
        battery.connection_resistance_ohm, battery.n_series, battery.n_parallel
    )


def _ecm_cell_tables(battery: Any) -> Any:
    """The ECM pack's cell tables: the files, or the built-in LFP tables."""
    from nrmm.powertrain.pack import LFP_CELL_TABLES, CellTables

    ocv_ref, r_ref = battery.cell_ocv_file, battery.cell_resistance_file
    if not ocv_ref and not r_ref:
        return LFP_CELL_TABLES
    if not (ocv_ref and r_ref):
        raise ValueError(
            "battery.cell_ocv_file, battery.cell_resistance_file: expected both files or neither"
        )
    ocv = read_map_file(ocv_ref, "battery.cell_ocv_file")
    r = read_map_file(r_ref, "battery.cell_resistance_file")
    wide = r.pivot(index="soc", columns="temperature_degC", values="resistance_ohm")
    try:
        return CellTables(
            soc=tuple(ocv["soc"].to_numpy(float)),
            ocv_V=tuple(ocv["ocv_V"].to_numpy(float)),
            resistance_soc=tuple(wide.index.to_numpy(float)),
            resistance_temperature_degC=tuple(wide.columns.to_numpy(float)),
            resistance_ohm=tuple(tuple(row) for row in wide.to_numpy(float)),
            source=f"{ocv_ref} and {r_ref}",
        )
    except ValueError as err:
        raise ValueError(f"battery.cell_ocv_file/cell_resistance_file: {err}") from None


def cell_table_frames(cell: Any) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A :class:`~nrmm.powertrain.pack.CellTables` as the two tables of its map files:
    ``battery.cell_ocv_file`` and ``battery.cell_resistance_file`` (the inverse of
    :func:`cell_tables_of`)."""
    ocv = pd.DataFrame({"soc": cell.soc, "ocv_V": cell.ocv_V})
    rows = [
        (s, t, cell.resistance_ohm[i][j])
        for i, s in enumerate(cell.resistance_soc)
        for j, t in enumerate(cell.resistance_temperature_degC)
    ]
    resistance = pd.DataFrame(rows, columns=["soc", "temperature_degC", "resistance_ohm"])
    return ocv, resistance


def write_cell_table_files(cell: Any, ocv_path: Path, resistance_path: Path) -> None:
    """Write :func:`cell_table_frames` to the two files (atomically; full float precision, so
    the tables read back equal)."""
    from nrmm.signals.io import atomic_file

    for frame, path in zip(cell_table_frames(cell), (ocv_path, resistance_path), strict=True):
        with atomic_file(path) as tmp:
            frame.to_csv(tmp, index=False)  # shortest repr: reads back equal
