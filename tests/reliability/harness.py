"""Running ``nrmm`` on hostile inputs and checking that it fails cleanly and loses nothing.

:func:`run_hostile` drives :func:`nrmm.cli.main.main` in-process, snapshots every input file's
bytes before and compares after, and classifies the outcome. :data:`TALLY` counts the campaign
(inputs tried, rejected cleanly, accepted, tracebacks, data lost); ``conftest.py`` prints it at
the end of the session and writes it to ``$NRMM_RELIABILITY_TALLY`` when that is set.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from nrmm.cli.main import main

TALLY: Counter[str] = Counter()


@dataclass(frozen=True)
class Outcome:
    status: int
    stdout: str
    stderr: str

    @property
    def error_lines(self) -> list[str]:
        """Standard-error lines that are not warnings or progress bars."""
        lines = [ln for ln in self.stderr.replace("\r", "\n").splitlines() if ln.strip()]
        return [
            ln
            for ln in lines
            if not ln.startswith("nrmm: warning:")
            and "it/s" not in ln
            and "step/s" not in ln
            and not ln.lstrip().startswith(("dp:", "|"))
            and "%|" not in ln
        ]


def snapshot(paths: Iterable[str | os.PathLike[str]]) -> dict[Path, bytes | None]:
    """Bytes of every file (folders: every file below them)."""
    shot: dict[Path, bytes | None] = {}
    for item in paths:
        path = Path(item)
        if path.is_dir():
            for file in sorted(p for p in path.rglob("*") if p.is_file()):
                shot[file] = file.read_bytes()
        else:
            shot[path] = path.read_bytes() if path.is_file() else None
    return shot


def run(argv: Sequence[str]) -> Outcome:
    """``nrmm argv`` in-process with its output captured."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main([str(a) for a in argv])
        except SystemExit as stop:  # must not happen: main returns the status
            status = -1000 - int(stop.code or 0)
    return Outcome(status, out.getvalue(), err.getvalue())


def run_hostile(
    argv: Sequence[str],
    inputs: Iterable[str | os.PathLike[str]],
    allowed: Iterable[int] = (2,),
) -> Outcome:
    """Run ``argv`` on hostile ``inputs``; assert a clean outcome and byte-identical inputs.

    Clean means: the exit status is in ``allowed``, nothing escaped as a traceback, and a
    failure (status 2) is reported as exactly one ``nrmm: ...`` line on standard error.
    """
    inputs = list(inputs)
    before = snapshot(inputs)
    outcome = run(argv)
    after = snapshot(inputs)
    TALLY["inputs tried"] += 1
    lost = [str(p) for p, data in before.items() if after.get(p) != data]
    traceback = (
        "Traceback" in outcome.stderr or outcome.status in (70, -1000) or (outcome.status < -1000)
    )
    TALLY["data lost"] += bool(lost)
    TALLY["tracebacks or internal errors"] += traceback
    if outcome.status == 0:
        TALLY["accepted (usable input)"] += 1
    elif not traceback:
        TALLY["rejected cleanly"] += 1
    assert not lost, f"nrmm {' '.join(map(str, argv))}: changed input(s) {lost}"
    assert not traceback, f"nrmm {' '.join(map(str, argv))}: {outcome.stderr[-2000:]}"
    assert outcome.status in tuple(allowed), (
        f"nrmm {' '.join(map(str, argv))}: status {outcome.status}\n{outcome.stderr[-2000:]}"
    )
    if outcome.status == 2:
        lines = outcome.error_lines
        assert len(lines) == 1 and lines[0].startswith("nrmm: "), outcome.stderr
        assert "np.float64" not in lines[0] and "Error(" not in lines[0], lines[0]
    return outcome
