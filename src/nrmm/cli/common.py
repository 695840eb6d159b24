"""Helpers shared by the command modules: JSON output and error reporting."""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable
from typing import Any

from nrmm.cli.errors import EXIT_BAD_INPUT, clean_numbers, describe

__all__ = ["command", "emit", "fail"]

# set by nrmm.cli.main from --debug: failures then propagate with their traceback
DEBUG = False

_BAD_INPUT = (ValueError, TypeError, OSError, UnicodeError)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def emit(payload: dict[str, Any], as_json: bool, text: str) -> None:
    """Print ``text`` for people, or with ``as_json`` one JSON line of ``payload`` last."""
    if text:
        print(text)
    if as_json:
        print(json.dumps(_jsonable(payload), sort_keys=True))


def fail(message: str, as_json: bool = False, status: int = EXIT_BAD_INPUT) -> int:
    """Report an error as one line on standard error (and as JSON with ``as_json``); return
    ``status`` (default 2, bad input)."""
    message = " ".join(clean_numbers(message).split())
    print(f"nrmm: {message}", file=sys.stderr)
    if as_json:
        print(json.dumps({"ok": False, "error": message}))
    return status


def command(func: Callable[[Any], int]) -> Callable[[Any], int]:
    """Make a command function return status 2 with one line for a failure of its input (bad
    file, value or option, or what the operating system refuses) instead of raising, so it
    keeps its contract (namespace in, exit status out) when called without :func:`main`."""

    @functools.wraps(func)
    def run(args: Any) -> int:
        try:
            return func(args)
        except _BAD_INPUT as exc:
            if DEBUG:
                raise
            return fail(describe(exc), bool(getattr(args, "json", False)))

    return run
