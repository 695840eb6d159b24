"""The reliability campaign's tally, printed at the end of the session."""

from __future__ import annotations

import json
import os

import pytest

from tests.reliability import corpus
from tests.reliability.harness import TALLY, run


@pytest.fixture(scope="session")
def valid_inputs(tmp_path_factory):
    """A valid measurement, the ecm2rc model fitted to it and a valid duty cycle (once)."""
    root = tmp_path_factory.mktemp("valid")
    good = root / "good.csv"
    corpus.cell_table().to_csv(good, index=False)
    model = root / "model.json"
    argv = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        good,
        "--capacity-Ah",
        corpus.CAPACITY_AH,
        "--out",
        model,
    ]
    outcome = run(argv)
    assert outcome.status == 0, outcome.stderr
    cycle = root / "cycle.csv"
    corpus.duty_cycle().to_csv(cycle, index=False)
    return {"good": good, "model": model, "cycle": cycle}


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
