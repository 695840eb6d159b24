"""Entry point of the ``nrmm`` command.

Each command group lives in its own module with ``add_parser(subparsers)``; the parser it adds
sets ``func`` to a callable taking the parsed namespace and returning the exit status.
Commands that report figures accept ``--json`` and then print one JSON object on the last line
of standard output (:func:`nrmm.cli.common.emit`).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from nrmm.cli import (
    battery_cmd,
    cycles_cmd,
    data_cmd,
    demo_cmd,
    lab_cmd,
    report_cmd,
    simulate_cmd,
    sweep_cmd,
)

__all__ = ["build_parser", "main"]

COMMAND_MODULES = (
    demo_cmd,
    data_cmd,
    lab_cmd,
    battery_cmd,
    cycles_cmd,
    simulate_cmd,
    sweep_cmd,
    report_cmd,
)


def build_parser() -> argparse.ArgumentParser:
    """The full ``nrmm`` parser with every registered command."""
    parser = argparse.ArgumentParser(
        prog="nrmm",
        description="Energy and battery management for non-road hybrid machinery.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nrmm`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
