"""``nrmm data check FILE...``: read any supported file, print its summary or its errors."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import command, emit
from nrmm.cli.errors import describe
from nrmm.cli.measurements import (
    MeasurementOptions,
    add_measurement_options,
    read_table,
    table_findings,
)

__all__ = ["add_parser", "check_file"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm data``."""
    data = subparsers.add_parser("data", help="inspect measurement and duty-cycle files")
    data_sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND", required=True)
    check = data_sub.add_parser(
        "check",
        help="read files, print their summary or validation errors (exit 0 only if all usable)",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help=".parquet, .csv or .mat file")
    check.add_argument(
        "--capacity-Ah",
        type=float,
        default=None,
        dest="capacity_Ah",
        help="capacity for the reference SoC of Panasonic .mat files (default: rated 2.9 Ah)",
    )
    add_measurement_options(check)
    check.add_argument("--json", action="store_true", help="print one JSON object last")
    check.set_defaults(func=run_check)


def check_file(
    path: str, capacity_Ah: float | None = None, options: MeasurementOptions | None = None
) -> dict[str, Any]:
    """Summary of one file, or ``{"ok": False, "error": ...}`` if it is not usable.

    A file with a ``load_power_W`` column is read as a duty cycle, any other as a measurement
    (with the tester-export ``options``). A measurement is usable when it also passes the
    plausibility checks (current limit, counted SoC) for its stated capacity.
    """
    from nrmm.signals import summarize

    options = options or MeasurementOptions()
    if not options.converts and _is_duty_cycle(path):
        return _check_duty_cycle(path, options.accept_implausible)
    try:
        table = read_table(path, options, capacity_Ah)
    except (ValueError, TypeError, OSError) as err:
        return {"ok": False, "error": describe(err)}
    stated = table.attrs.get("capacity_Ah")
    findings = table_findings(table, path, None if stated is None else float(stated))
    if findings and not options.accept_implausible:
        return {"ok": False, "error": "; ".join(findings)}
    return {"ok": True, "kind": "measurement", "warnings": findings, **summarize(table)}


def _is_duty_cycle(path: str) -> bool:
    import pandas as pd

    suffix = path.lower().rsplit(".", 1)[-1]
    try:
        if suffix == "csv":
            columns = pd.read_csv(path, nrows=0).columns
        elif suffix == "parquet":
            import pyarrow.parquet as pq

            columns = pq.read_schema(path).names
        else:
            return False
    except Exception:  # unreadable: let the measurement reader name the problem
        return False
    return "load_power_W" in columns


def _check_duty_cycle(path: str, accept_implausible: bool = False) -> dict[str, Any]:
    """A duty cycle is usable when it reads and its load is plausible for the shipped machine
    (Table 5.1, engine + ISG): not kW in the W column, not beyond what the machine carries."""
    from nrmm.cycles import read_duty_cycle
    from nrmm.powertrain import load_powertrain_config
    from nrmm.signals.io import check_csv_complete

    try:
        if path.lower().endswith(".csv"):
            check_csv_complete(path)
        table = read_duty_cycle(path)
    except (ValueError, TypeError, OSError) as err:
        return {"ok": False, "error": describe(err)}
    from nrmm.cli.run_outputs import check_load
    from nrmm.signals.plausibility import ImplausibleInputError

    try:
        config = load_powertrain_config(None)
        warnings = check_load(table, config, "hybrid", path, accept_implausible)
    except ImplausibleInputError as err:
        return {"ok": False, "error": str(err)}
    t = table["time_s"].to_numpy(float)
    power = table["load_power_W"].to_numpy(float)
    return {
        "ok": True,
        "kind": "duty-cycle",
        "warnings": warnings,
        "n_samples": len(table),
        "duration_s": float(t[-1] - t[0]),
        "dt_s": float(t[1] - t[0]),
        "mean_load_power_W": float(power.mean()),
        "max_load_power_W": float(power.max()),
        "columns": list(table.columns),
    }


def _format_duty_cycle(path: str, result: dict[str, Any]) -> str:
    return (
        f"{path}: usable duty cycle\n  samples   {result['n_samples']}, duration "
        f"{result['duration_s']:.2f} s at {result['dt_s']:g} s\n  load      mean "
        f"{result['mean_load_power_W'] / 1e3:.1f} kW, max {result['max_load_power_W'] / 1e3:.1f} kW"
        f"\n  columns   {', '.join(result['columns'])}"
    )


@command
def run_check(args: argparse.Namespace) -> int:
    """Run ``nrmm data check``."""
    from nrmm.signals.summary import format_summary

    options = MeasurementOptions.from_args(args)
    results = {path: check_file(path, args.capacity_Ah, options) for path in args.files}
    lines = []
    for path, result in results.items():
        if not result["ok"]:
            lines.append(f"{path}: NOT usable\n  {result['error']}")
        elif result["kind"] == "duty-cycle":
            lines.append(_format_duty_cycle(path, result))
        else:
            lines.append(format_summary(path, result))
    all_ok = all(r["ok"] for r in results.values())
    emit({"ok": all_ok, "files": results}, args.json, "\n".join(lines))
    return 0 if all_ok else 1
