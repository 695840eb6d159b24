"""The JSON result cache shared by the experiment scripts (`python experiments/exp_*.py`).

A stage's result is stored as ``folder/name.json`` together with its *provenance*: the stage's
configuration, a hash of the library's code (every ``src/nrmm/**.py`` file, docstrings and
comments left out, and the package data under ``src/nrmm/data``), the commit and the date it
was computed. The cache key is the hash of configuration and code together, so a cached result
is reused only for the same settings on the same code: after a change to the settings or to
what ``src/nrmm`` computes, the stage is recomputed and the script says why. Set
``NRMM_ALLOW_STALE=1`` to reuse a result computed by other code anyway (it is then reported as
stale on every read, and the results page carries the commit it came from); a result of
another configuration is recomputed even then.

The key covers ``src/nrmm`` only, not the experiment scripts: a change to how a script *reports*
does not discard hours of computation, a change to what it *computes* must change the
configuration it passes.
"""

from __future__ import annotations

import ast
import datetime as _dt
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from functools import cache
from pathlib import Path
from typing import Any

from _results import ROOT, script_version

SOURCE = ROOT / "src" / "nrmm"
PROVENANCE = "provenance"


def _code_of(path: Path) -> str:
    """The module's syntax tree without docstrings: what it computes, not how it is documented
    (comments and formatting are not in the tree either)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False)


@cache
def source_hash() -> str:
    """SHA-256 (first 16 hex digits) over the paths and the code of ``src/nrmm/**.py`` and the
    bytes of the package data (``src/nrmm/data/**``: maps, the shipped cell model, curves).

    Hashes each module's syntax tree without docstrings, so editing documentation does not
    discard results while any change to what the code does, or to the data it reads, makes
    them stale.
    """
    digest = hashlib.sha256()
    for path in sorted(SOURCE.rglob("*.py")):
        digest.update(path.relative_to(SOURCE).as_posix().encode())
        digest.update(b"\0")
        digest.update(_code_of(path).encode())
        digest.update(b"\0")
    for path in sorted(p for p in (SOURCE / "data").rglob("*") if p.is_file()):
        if path.suffix in (".py", ".pyc", ".md"):  # code above; licence notices
            continue
        digest.update(path.relative_to(SOURCE).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def cache_key(config: Mapping[str, Any]) -> str:
    """The key of one stage: hash of its configuration (as canonical JSON) and the source."""
    text = json.dumps(config, sort_keys=True, default=str)
    return hashlib.sha256(f"{text}\0{source_hash()}".encode()).hexdigest()[:16]


def _canonical(config: Any) -> str:
    return json.dumps(config, sort_keys=True, default=str)


def _stale_reason(stored: dict[str, Any], config: Mapping[str, Any]) -> tuple[str | None, bool]:
    """Why a stored result is not this stage's on this code (None: it is), and whether
    ``NRMM_ALLOW_STALE`` may reuse it: only when the configuration is the same and the code
    alone differs (a result of other settings is never this stage's)."""
    prov = stored.get(PROVENANCE)
    if not isinstance(prov, dict):
        return "no provenance recorded (written before results were keyed)", True
    if prov.get("cache_key") == cache_key(config):
        return None, True
    if "config" in prov and _canonical(prov["config"]) != _canonical(config):
        return "computed with another configuration", False
    if prov.get("source_hash") != source_hash():
        return f"computed by other code (commit {prov.get('commit', '?')})", True
    return "computed with another configuration", False


def cached_json(
    folder: Path,
    name: str,
    force: bool,
    compute: Callable[[], dict[str, Any]],
    config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``folder/name.json`` if it holds this stage's result for ``config`` on this code, else
    ``compute()`` stored there.

    ``config`` is every setting the result depends on (JSON-serialisable; default: the stage
    name alone). The result gets its wall time as ``wall_s`` and a ``provenance`` entry
    (``cache_key``, ``config``, ``source_hash``, ``commit``, ``date``); it is written through a
    temporary file and an atomic rename, so an interrupted run leaves the previous result or
    none, never half a file.
    """
    config = dict(config) if config is not None else {"stage": name}
    path = folder / f"{name}.json"
    if path.exists() and not force:
        stored = json.loads(path.read_text())
        reason, reusable = _stale_reason(stored, config)
        if reason is None:
            return stored
        if reusable and os.environ.get("NRMM_ALLOW_STALE") == "1":
            print(f"STALE {path}: {reason}; reused (NRMM_ALLOW_STALE=1)", file=sys.stderr)
            stored.setdefault(PROVENANCE, {})["stale"] = reason
            return stored
        print(f"recomputing {path}: {reason}", file=sys.stderr)
    start = time.perf_counter()
    result = compute()
    result["wall_s"] = time.perf_counter() - start
    result[PROVENANCE] = {
        "cache_key": cache_key(config),
        "config": config,
        "source_hash": source_hash(),
        "commit": script_version(),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)
    return result


def commits_of(results: Any) -> list[str]:
    """The distinct commits recorded in the provenance of (nested) cached results, in order."""
    found: list[str] = []

    def walk(obj: Any) -> None:
        if isinstance(obj, dict):
            prov = obj.get(PROVENANCE)
            if isinstance(prov, dict) and "commit" in prov:
                label = str(prov["commit"]) + (" (stale)" if prov.get("stale") else "")
                if label not in found:
                    found.append(label)
            for value in obj.values():
                walk(value)
        elif isinstance(obj, list | tuple):
            for value in obj:
                walk(value)

    walk(results)
    return found
