"""The JSON result cache shared by the experiment scripts (`python experiments/exp_*.py`)."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def cached_json(
    folder: Path, name: str, force: bool, compute: Callable[[], dict[str, Any]]
) -> dict[str, Any]:
    """``folder/name.json`` if it exists (and not ``force``), else ``compute()`` stored there.

    The result gets its wall time as ``wall_s``; it is written through a temporary file and an
    atomic rename, so an interrupted run leaves the previous result or none, never half a file.
    """
    path = folder / f"{name}.json"
    if path.exists() and not force:
        return json.loads(path.read_text())
    start = time.perf_counter()
    result = compute()
    result["wall_s"] = time.perf_counter() - start
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)
    return result
