"""The reliability campaign's tally, printed at the end of the session."""

from __future__ import annotations

import json
import os

from tests.reliability.harness import TALLY


def pytest_terminal_summary(terminalreporter):  # pytest hook
    if not TALLY:
        return
    terminalreporter.write_sep("-", "nrmm reliability campaign")
    for key in sorted(TALLY):
        terminalreporter.write_line(f"{key}: {TALLY[key]}")
    target = os.environ.get("NRMM_RELIABILITY_TALLY")
    if target:
        with open(target, "w", encoding="utf-8") as handle:
            json.dump(dict(TALLY), handle, indent=2, sort_keys=True)
