"""``nrmm demo``: the main job end to end on the shipped defaults, writing a report folder."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import emit

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm demo``."""
    demo = subparsers.add_parser("demo", help="run the main job on shipped defaults")
    demo.add_argument("--out", default="results/demo", help="report folder (default results/demo)")
    demo.add_argument("--json", action="store_true", help="print one JSON object last")
    demo.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    """Run ``nrmm demo``."""
    from nrmm.reporting.demo import run_demo_report

    payload = run_demo_report(args.out)
    emit(payload, args.json, f"demo report written to {payload['report']}")
    return 0
