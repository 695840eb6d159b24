"""Cell-model files on the command line: read with a size bound and the file named in every
error; written atomically, readable by others, with the input warnings recorded."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nrmm.cli.errors import CliError
from nrmm.signals.io import atomic_write_text

__all__ = ["MAX_MODEL_BYTES", "read_model", "write_model"]

MAX_MODEL_BYTES = 64 * 2**20  # the largest shipped-size LMN is well under 1 MB


def read_model(path: str | Path, option: str = "--model") -> Any:
    """Load a model file; every failure of its content is a ValueError naming the file."""
    from nrmm.battery.models.io import load_model

    path = Path(path)
    if not path.is_file():
        raise CliError(f"{option} {path}", "no such file", "expected a model file (.json)")
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise CliError(
            f"{path}", f"{size} bytes", f"expected a model file of at most {MAX_MODEL_BYTES} bytes"
        )
    _reject_non_finite_json(path)
    try:
        return load_model(path)
    except ValueError as exc:
        if str(path) in str(exc):
            raise
        raise CliError(str(path), str(exc), "expected a model file written by nrmm") from None
    except (KeyError, TypeError, IndexError, AttributeError, RecursionError) as exc:
        # a JSON file of the right format whose content has the wrong shape reaches the model
        # constructors, which index it without checks
        detail = f"missing field {exc.args[0]!r}" if isinstance(exc, KeyError) else str(exc)
        raise CliError(
            str(path), f"damaged model content ({detail})", "expected a model file written by nrmm"
        ) from None


class _NonFiniteError(Exception):
    """A NaN or infinity in a model file (JSON allows them; a model must not hold them)."""


def _reject_non_finite_json(path: Path) -> None:
    """JSON has no NaN or Infinity; Python's reader accepts them, a model must not hold them."""

    def refuse(constant: str) -> Any:
        raise _NonFiniteError(constant)

    try:
        json.loads(path.read_bytes(), parse_constant=refuse)
    except _NonFiniteError as found:
        raise CliError(
            str(path), f"holds the non-JSON number {found}", "expected finite numbers"
        ) from None
    except (ValueError, RecursionError):
        return  # not JSON at all: the loader names the problem


def write_model(model: Any, path: Path, warnings: Sequence[str] = ()) -> Path:
    """Write ``model`` as JSON to ``path`` atomically; accepted input warnings go in the file."""
    from nrmm.battery.models.io import model_to_dict

    data = model_to_dict(model)
    if warnings:
        data["input_warnings"] = list(warnings)
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except ValueError:
        raise CliError(
            str(path), "the fitted model holds non-finite numbers", "expected a finite fit"
        ) from None
    atomic_write_text(text, path)
    return path
