"""Outputs that never destroy inputs: guards checked before any work, and owned output folders.

* :func:`guard_output_file`: a file output must carry a suffix its content needs, must not
  resolve (through symlinks, ``..`` or hard links) to any input, and must not land in a folder
  another command's output owns.
* :class:`OutputFolder`: a folder output (``simulate``, ``report``, ``demo``) holds a marker
  file ``.nrmm-output.json`` naming the command and its configuration. Running the same
  command with the same configuration again resumes into it; a different configuration is
  refused unless ``--overwrite``; a folder of another command is always refused. A folder
  created by a run that then fails is removed again if nothing was finished in it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from nrmm.cli.errors import CliError
from nrmm.signals.io import atomic_write_text

__all__ = ["MARKER", "OutputFolder", "file_digest", "guard_output_file", "owner_of"]

MARKER = ".nrmm-output.json"
# folders nrmm simulate wrote before it marked its folders: recognised by their files
_LEGACY_OWNERS = {
    "simulate": ("summary.json", "per_repetition.csv"),
    "report": ("summary.json", "comparison.csv", "index.html"),
    "demo": ("summary.json", "index.html", "lab_soc_validation.parquet"),
}


def file_digest(path: str | os.PathLike[str]) -> str | None:
    """SHA-256 of a file's bytes (``None`` for a missing file), for configuration identity."""
    path = Path(path)
    if not path.is_file():
        return None
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def owner_of(folder: Path) -> str | None:
    """The command whose output ``folder`` is (its marker, or the files it leaves), else None."""
    marker = folder / MARKER
    if marker.is_file():
        try:
            return str(json.loads(marker.read_text(encoding="utf-8"))["command"])
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            return "unknown"
    for command, names in _LEGACY_OWNERS.items():
        if all((folder / n).is_file() for n in names):
            return command
    return None


def guard_output_file(
    out: str | os.PathLike[str],
    inputs: Iterable[str | os.PathLike[str]],
    suffixes: Iterable[str],
    option: str = "--out",
) -> Path:
    """Check a file output before any work; return it as a path."""
    path = Path(out)
    allowed = tuple(s.lower() for s in suffixes)
    if path.suffix.lower() not in allowed:
        raise CliError(
            f"{option} {out}",
            f"unsupported suffix '{path.suffix}'",
            f"expected {', '.join(allowed)}",
        )
    if path.is_dir():
        raise CliError(f"{option} {out}", "is a folder", "expected a file name")
    _refuse_inputs(path, inputs, option)
    for parent in _existing_parents(path):
        owner = owner_of(parent)
        if owner is not None:
            raise CliError(
                f"{option} {out}",
                f"lies in {parent}, the output folder of nrmm {owner}",
                "expected a path outside it (its files belong together)",
            )
    return path


class OutputFolder:
    """A folder output owned by ``command`` with ``configuration`` (see the module docstring).

    Use as a context manager around the work; call :meth:`finish` when everything is written.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        command: str,
        configuration: Mapping[str, Any],
        inputs: Iterable[str | os.PathLike[str]] = (),
        overwrite: bool = False,
        option: str = "--out",
    ) -> None:
        self.path = Path(out)
        self.command = command
        self.configuration = json.loads(json.dumps(dict(configuration), default=str))
        self.resumed = False
        self.previous: dict[str, Any] = {}
        self._created = False
        subject = f"{option} {out}"
        if self.path.exists() and not self.path.is_dir():
            raise CliError(subject, "is a file", "expected a folder (new or of this command)")
        _refuse_inputs(self.path, inputs, option, folders=True)
        for parent in _existing_parents(self.path):
            owner = owner_of(parent)
            if owner is not None:
                raise CliError(
                    subject,
                    f"lies in {parent}, the output folder of nrmm {owner}",
                    "expected a folder outside it",
                )
        if self.path.is_dir():
            self._check_existing(subject, overwrite)

    def _check_existing(self, subject: str, overwrite: bool) -> None:
        owner = owner_of(self.path)
        if owner is None:
            if any(self.path.iterdir()) and not overwrite:
                raise CliError(
                    subject,
                    "exists and holds files nrmm did not write there",
                    "expected a new or empty folder (or --overwrite to write into it)",
                )
            return
        if owner != self.command:
            raise CliError(
                subject,
                f"is the output folder of nrmm {owner}",
                f"expected a new folder or one of nrmm {self.command}",
            )
        marker = self.path / MARKER
        self.previous = json.loads(marker.read_text(encoding="utf-8")) if marker.is_file() else {}
        same = self.previous.get("configuration") == self.configuration
        if not same and not overwrite:
            changed = _changed_keys(self.previous.get("configuration"), self.configuration)
            raise CliError(
                subject,
                f"holds a run of nrmm {self.command} with a different configuration "
                f"(differs in: {', '.join(changed) or 'unknown, no record'})",
                "expected the same configuration to resume, or --overwrite to replace it",
            )
        self.resumed = same

    @property
    def complete(self) -> bool:
        """True when the folder holds a finished run of the same configuration."""
        return self.resumed and bool(self.previous.get("complete"))

    def __enter__(self) -> OutputFolder:
        self._created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self._mark(complete=False)
        return self

    def finish(self, **metadata: Any) -> None:
        """Mark the run finished (with ``metadata`` recorded in the marker)."""
        self._mark(complete=True, **metadata)

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is None or not self._created:
            return
        leftovers = [p for p in self.path.rglob("*") if p.is_file() and p.name != MARKER]
        if not leftovers:  # nothing finished (at most empty sub-folders): leave no folder
            shutil.rmtree(self.path, ignore_errors=True)

    def _mark(self, complete: bool, **metadata: Any) -> None:
        record = {
            "command": self.command,
            "configuration": self.configuration,
            "complete": complete,
            **metadata,
        }
        text = json.dumps(record, indent=2, sort_keys=True, default=str)
        atomic_write_text(text + "\n", self.path / MARKER)


def _refuse_inputs(
    out: Path, inputs: Iterable[str | os.PathLike[str]], option: str, folders: bool = False
) -> None:
    target = out.resolve()
    for item in inputs:
        source = Path(item)
        resolved = source.resolve()
        same = target == resolved or (
            out.exists() and source.exists() and os.path.samefile(out, source)
        )
        if same:
            raise CliError(
                f"{option} {out}",
                f"is the input {item}",
                "expected an output path that is not one of the inputs",
            )
        if folders and (resolved in target.parents or target in resolved.parents):
            raise CliError(
                f"{option} {out}",
                f"contains or lies in the input {item}",
                "expected an output folder apart from the inputs",
            )


def _existing_parents(path: Path) -> list[Path]:
    """The folders above ``path`` that exist; a file among them is refused (nothing can be
    created below a file)."""
    for parent in path.resolve().parents:
        if parent.exists() and not parent.is_dir():
            raise CliError(
                str(path), f"{parent} is a file", "expected a folder at that place in the path"
            )
    return [p for p in path.resolve().parents if p.is_dir()]


def _changed_keys(before: Any, after: Mapping[str, Any]) -> list[str]:
    if not isinstance(before, dict):
        return []
    keys = sorted(set(before) | set(after))
    return [k for k in keys if before.get(k) != after.get(k)]
