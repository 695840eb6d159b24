"""Helpers shared by the command modules: JSON output and error reporting."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from nrmm.cli.errors import EXIT_BAD_INPUT, clean_numbers

__all__ = ["emit", "fail"]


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
