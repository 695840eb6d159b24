"""``nrmm data check FILE...``: read any supported file, print its summary or its errors."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import emit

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
    check.add_argument("--json", action="store_true", help="print one JSON object last")
    check.set_defaults(func=run_check)


def check_file(path: str, capacity_Ah: float | None = None) -> dict[str, Any]:
    """Summary of one file, or ``{"ok": False, "error": ...}`` if it is not usable."""
    from nrmm.signals import read_measurement, summarize

    kwargs = {"capacity_Ah": capacity_Ah} if capacity_Ah and path.lower().endswith(".mat") else {}
    try:
        table = read_measurement(path, **kwargs)
    except (ValueError, TypeError) as err:
        return {"ok": False, "error": str(err)}
    return {"ok": True, "kind": "measurement", **summarize(table)}


def run_check(args: argparse.Namespace) -> int:
    """Run ``nrmm data check``."""
    from nrmm.signals.summary import format_summary

    results = {path: check_file(path, args.capacity_Ah) for path in args.files}
    lines = []
    for path, result in results.items():
        lines.append(
            format_summary(path, result)
            if result["ok"]
            else f"{path}: NOT usable\n  {result['error']}"
        )
    all_ok = all(r["ok"] for r in results.values())
    emit({"ok": all_ok, "files": results}, args.json, "\n".join(lines))
    return 0 if all_ok else 1
