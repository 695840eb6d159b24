"""``nrmm demo``: the main job end to end on the shipped defaults, writing a report folder."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import command, emit
from nrmm.cli.outputs import OutputFolder

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm demo``."""
    demo = subparsers.add_parser(
        "demo",
        help="run the main job on shipped defaults",
        description="The virtual cell on the bench, cell models identified from one bench run "
        "and validated on another, SoC estimation on it, and the wheel loader on reference "
        "cycle 1 with conventional, hybrid-rule, hybrid-mpc, ECMS and the DP's optimum (the "
        "hybrids with the BMS in the loop); one HTML report. About 2 minutes from an empty "
        "cache; the lab runs and cell models are cached for the next run.",
    )
    demo.add_argument("--out", default="results/demo", help="report folder (default results/demo)")
    demo.add_argument(
        "--machine",
        default=None,
        metavar="FILE",
        help="machine file for the machine part (default: the shipped wheel loader; nrmm "
        "machine default --out FILE writes it for editing)",
    )
    demo.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an existing folder nrmm did not mark as a demo (default: refuse)",
    )
    demo.add_argument(
        "--json", action="store_true", help="print the summary as one JSON object last"
    )
    demo.set_defaults(func=run_demo)


@command
def run_demo(args: argparse.Namespace) -> int:
    """Run ``nrmm demo``."""
    from nrmm.cli.outputs import file_digest
    from nrmm.cli.run_outputs import read_machine_file
    from nrmm.reporting.demo import run_demo_report

    config = read_machine_file(args.machine)  # checked before any work
    # running the demo again into its own folder redoes it
    configuration = {"machine_sha256": file_digest(args.machine)} if args.machine else {}
    folder = OutputFolder(args.out, "demo", configuration, overwrite=args.overwrite)
    with folder:
        payload = run_demo_report(args.out, config=config)
        folder.finish()
    emit(payload, args.json, f"demo report written to {payload['report']}")
    return 0
