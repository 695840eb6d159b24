"""``nrmm report``: results folders of ``nrmm simulate`` -> one HTML report comparing them."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import emit, fail

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm report``."""
    report = subparsers.add_parser(
        "report",
        help="results folders -> HTML report with plots and tables",
        description="Compare output folders of `nrmm simulate` (the first is the baseline): "
        "fuel and emissions per cycle and their change, SoC change, time series and engine "
        "operating points. Writes index.html, comparison.csv, summary.json and PNGs to --out.",
    )
    report.add_argument(
        "folders",
        nargs="+",
        metavar="FOLDER",
        help="nrmm simulate --out folders, or one nrmm sweep folder",
    )
    report.add_argument("--out", required=True, help="report folder")
    report.add_argument(
        "--label", action="append", default=None, help="a name per folder, in order (repeat)"
    )
    report.add_argument("--config", default=None, help="powertrain TOML of the runs (BSFC map)")
    report.add_argument("--json", action="store_true", help="print one JSON object last")
    report.set_defaults(func=run_report)


def run_report(args: argparse.Namespace) -> int:
    """Run ``nrmm report``."""
    from nrmm.reporting.report import build_report
    from nrmm.reporting.study_report import build_study_report, is_study_folder

    if len(args.folders) == 1 and is_study_folder(args.folders[0]):
        try:
            payload = build_study_report(args.folders[0], args.out)
        except (ValueError, OSError) as exc:
            return fail(str(exc), args.json)
        emit(payload, args.json, f"study report written to {payload['report']}")
        return 0
    try:
        payload = build_report(args.folders, args.out, labels=args.label, config=args.config)
    except (ValueError, TypeError) as exc:
        return fail(str(exc), args.json)
    lines = [f"report written to {payload['report']} (baseline {payload['baseline']})"]
    for run in payload["runs"]:
        lines.append(
            f"  {run['label']}: fuel {run['fuel_g']:.1f} g ({100 * run['fuel_g_change']:+.1f} %), "
            f"soot {run['soot_g']:.3f} g ({100 * run['soot_g_change']:+.1f} %), "
            f"NOx {run['nox_g']:.2f} g ({100 * run['nox_g_change']:+.1f} %), "
            f"SoC change {_soc(run['delta_soc'])}"
        )
    emit(payload, args.json, "\n".join(lines))
    return 0


def _soc(value: Any) -> str:
    return "-" if value is None else f"{value:+.4f}"
