"""``nrmm report``: results folders of ``nrmm simulate`` -> one HTML report comparing them."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from nrmm.cli.common import command, emit, fail
from nrmm.cli.outputs import OutputFolder, file_digest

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
    report.add_argument(
        "--machine", default=None, metavar="FILE", help="machine file of the runs (BSFC map)"
    )
    report.add_argument("--config", dest="machine", help=argparse.SUPPRESS)  # deprecated alias
    report.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a report of different folders or options in --out (default: refuse)",
    )
    report.add_argument("--json", action="store_true", help="print one JSON object last")
    report.set_defaults(func=run_report)


@command
def run_report(args: argparse.Namespace) -> int:
    """Run ``nrmm report``."""
    from nrmm.reporting.report import build_report
    from nrmm.reporting.study_report import build_study_report, is_study_folder

    if len(args.folders) == 1 and is_study_folder(args.folders[0]):
        source = Path(args.folders[0])
        study: dict[str, Any] = {
            "study": str(source.resolve()),
            "results_sha256": file_digest(source / "results.parquet"),
        }
        owned = OutputFolder(args.out, "report", study, [source], args.overwrite)
        with owned:
            payload = build_study_report(source, args.out)
            owned.finish()
        emit(payload, args.json, f"study report written to {payload['report']}")
        return 0
    inputs = [*args.folders, *([args.machine] if args.machine else [])]
    configuration = {
        "folders": [str(Path(f).resolve()) for f in args.folders],
        "summaries_sha256": [file_digest(Path(f) / "summary.json") for f in args.folders],
        "labels": args.label,
        "config_sha256": file_digest(args.machine) if args.machine else None,
    }
    folder = OutputFolder(args.out, "report", configuration, inputs, overwrite=args.overwrite)
    try:
        with folder:
            payload = build_report(args.folders, args.out, labels=args.label, config=args.machine)
            folder.finish()
    except (ValueError, TypeError) as exc:
        return fail(str(exc), args.json)
    lines = [f"report written to {payload['report']} (baseline {payload['baseline']})"]
    for run in payload["runs"]:
        if run["stalled"]:
            lines.append(
                f"  {run['label']}: STALLED (engine died at t = {_num(run.get('stall_time_s'))} s):"
                f" fuel {run['fuel_g']:.1f} g until then, not comparable"
            )
            continue
        lines.append(
            f"  {run['label']}: fuel {run['fuel_g']:.1f} g ({_pct(run['fuel_g_change'])}), "
            f"soot {run['soot_g']:.3f} g ({_pct(run['soot_g_change'])}), "
            f"NOx {run['nox_g']:.2f} g ({_pct(run['nox_g_change'])}), "
            f"SoC change {_soc(run['delta_soc'])}"
        )
    emit(payload, args.json, "\n".join(lines))
    return 0


def _soc(value: Any) -> str:
    return "-" if value is None else f"{value:+.4f}"


def _pct(change: Any) -> str:
    return "-" if change is None else f"{100 * change:+.1f} %"


def _num(value: Any) -> str:
    return "?" if value is None else f"{value:.2f}"
