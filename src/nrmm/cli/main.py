"""Entry point of the ``nrmm`` command.

Each command group lives in its own module with ``add_parser(subparsers)``; the parser it adds
sets ``func`` to a callable taking the parsed namespace and returning the exit status.
Commands that report figures accept ``--json`` and then print one JSON object on the last line
of standard output (:func:`nrmm.cli.common.emit`).

Every failure leaves through :func:`main`: one line on standard error and the exit status of
:mod:`nrmm.cli.errors` (2 bad input, 130 interrupt), a traceback only with ``--debug``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Iterator, Sequence
from typing import NoReturn

from nrmm.cli import (
    battery_cmd,
    common,
    cycles_cmd,
    data_cmd,
    demo_cmd,
    lab_cmd,
    machine_cmd,
    report_cmd,
    simulate_cmd,
    sweep_cmd,
)
from nrmm.cli.common import fail
from nrmm.cli.errors import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    describe,
)

__all__ = ["build_parser", "main"]

COMMAND_MODULES = (
    demo_cmd,
    data_cmd,
    lab_cmd,
    battery_cmd,
    cycles_cmd,
    simulate_cmd,
    machine_cmd,
    sweep_cmd,
    report_cmd,
)

EPILOG = (
    "exit status: 0 success; 1 the verdict is negative (data check: a file is not usable); "
    "2 bad input (file, value, option) or the operating system refused a read or write; "
    "70 internal error; 130 interrupted. Errors are one line 'nrmm: <subject>: <problem>; "
    "<expected>'; --debug (anywhere) shows the traceback instead."
)

# failures a user can fix: bad files, values and options, and what the operating system refuses
_BAD_INPUT = (ValueError, TypeError, OSError, UnicodeError)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit with status 2."""

    def error(self, message: str) -> NoReturn:
        subject, _, problem = message.partition(": ")
        if subject.startswith("argument "):
            subject = subject.removeprefix("argument ").split("/")[-1]
        else:
            subject, problem = self.prog, message
        print(f"nrmm: {subject}: {problem}; see '{self.prog} --help'", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    """The full ``nrmm`` parser with every registered command."""
    parser = OneLineParser(
        prog="nrmm",
        description="Energy and battery management for non-road hybrid machinery.",
        epilog=EPILOG,
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of an error (also: NRMM_DEBUG=1)"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nrmm`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("NRMM_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    common.DEBUG = debug
    try:
        return _run(argv, debug)
    finally:
        common.DEBUG = False  # a command function called without main() reports, not raises


def _run(argv: list[str], debug: bool) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0) or a usage error (2, already reported)
        return int(stop.code or 0)
    if not hasattr(args, "func"):
        parser.print_help()
        return EXIT_BAD_INPUT
    as_json = bool(getattr(args, "json", False))
    try:
        _reject_non_finite(parser, args)
        return int(args.func(args))
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        if debug:
            raise
        message = "interrupted; finished outputs are kept, unfinished ones discarded"
        return fail(message, as_json, EXIT_INTERRUPTED)
    except _BAD_INPUT as exc:
        if debug:
            raise
        return fail(describe(exc), as_json, EXIT_BAD_INPUT)
    except Exception as exc:  # a bug: still one line, the traceback on request
        if debug:
            raise
        return fail(
            f"internal error ({type(exc).__name__}: {describe(exc)}); rerun with --debug for "
            "the traceback and report it",
            as_json,
            EXIT_INTERNAL,
        )


def _reject_non_finite(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Every number option must be finite (argparse's ``float`` accepts ``nan`` and ``inf``)."""
    options = dict(_option_names(parser))
    for dest, value in vars(args).items():
        values = value if isinstance(value, list | tuple) else [value]
        for item in values:
            if isinstance(item, float) and not math.isfinite(item):
                name = options.get(dest, dest)
                raise ValueError(f"{name}: expected a finite number, got {item}")


def _option_names(parser: argparse.ArgumentParser) -> Iterator[tuple[str, str]]:
    for action in parser._actions:  # argparse keeps its actions here; no public accessor
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _option_names(sub)
        elif action.option_strings:
            yield action.dest, max(action.option_strings, key=len)
        else:
            yield action.dest, action.metavar if isinstance(action.metavar, str) else action.dest


if __name__ == "__main__":
    sys.exit(main())
