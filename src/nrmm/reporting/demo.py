"""``nrmm demo``: the main job end to end on the shipped defaults, as a report folder.

1. The virtual lab: the capacity check of the 4.4 Ah LFP cell, a training run (random
   excitation) and a validation run (the SoC validation signal) at 25 °C through the
   procedure of section 3.1.1 (:mod:`nrmm.reporting.demo_cell`).
2. Cell models identified from the training run (an LMN with few local models and the
   ``ecm2rc`` baseline), run free on the validation run: measured vs model and the NRMSE.
3. SoC estimation on the validation run from a wrong start: the fuzzy observer on the LMN, the
   EKF on the ``ecm2rc``; true vs estimated SoC, RMSE after the first entry into the 2 % band.
4. The machine on reference cycle 1: conventional, ``hybrid-rule``, ``hybrid-mpc``, ECMS (the
   hybrids with the BMS in the loop) and the DP's offline optimum, replayed; a Table 5.3-style
   comparison, time series and the engine's operating points
   (:mod:`nrmm.reporting.demo_machine`).

Everything lands in one folder: PNG figures, the validation measurement table,
``summary.json`` and an ``index.html`` that shows them together
(:mod:`nrmm.reporting.demo_html`). Progress lines go to standard error. The lab runs, the
capacity check and the fitted cell models are cached (``$NRMM_CACHE``), so a second run is
faster.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from nrmm.signals.io import atomic_write_text

__all__ = ["run_demo_report"]

_DESCRIPTION = (
    "The virtual LFP cell on the bench, cell models identified from one bench run and "
    "validated on another, SoC estimation on that run, and the wheel loader with five energy "
    "managers on a reference cycle, on the shipped defaults."
)


def run_demo_report(
    out: str | os.PathLike[str],
    train_seconds: float = 600.0,
    validation_seconds: float = 900.0,
    config: Any = None,
    *,
    cycle: str = "reference-1",
    n_repeats: int = 3,
    dp_step_s: float = 1.0,
    cycle_seconds: float | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the demo into the folder ``out``; return its summary (also written as JSON).

    Parameters
    ----------
    out : path
        The report folder (created).
    train_seconds, validation_seconds : float
        Seconds of the training run (random excitation) and the validation run (SoC
        validation signal) on the bench.
    config : PowertrainConfig, optional
        The machine (e.g. from a machine file); default the shipped wheel loader.
    cycle : str
        The reference cycle of the machine part.
    n_repeats : int
        Passes of the cycle back to back (the cycle detection of ``hybrid-mpc`` needs two).
    dp_step_s : float
        The DP's time step in s (coarse: the demo's optimum takes seconds).
    cycle_seconds : float, optional
        Cut the cycle to its first seconds (shortened runs for tests).
    progress : bool
        Progress lines on standard error.
    """
    from nrmm.reporting.demo_cell import run_cell_part
    from nrmm.reporting.demo_html import demo_html
    from nrmm.reporting.demo_machine import run_machine_part

    for name, value in (
        ("train_seconds", train_seconds),
        ("validation_seconds", validation_seconds),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a number of seconds > 0, got {value!r}")
    if not (isinstance(n_repeats, int) and n_repeats >= 1):
        raise ValueError(f"n_repeats: expected an integer >= 1, got {n_repeats!r}")

    def say(text: str) -> None:
        if progress:
            print(f"demo: {text}", file=sys.stderr, flush=True)

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    cell = run_cell_part(folder, float(train_seconds), float(validation_seconds), say)
    timings["cell"] = time.perf_counter() - start
    start = time.perf_counter()
    machine = run_machine_part(
        folder, config, cycle, n_repeats, dp_step_s, say, cycle_seconds=cycle_seconds
    )
    timings["machine"] = time.perf_counter() - start
    summary = {
        "report": str(folder / "index.html"),
        "description": _DESCRIPTION,
        "cell": cell,
        "machine": machine,
        "timings_s": timings,
    }
    summary = _plain(summary)  # exactly what summary.json holds
    atomic_write_text(
        json.dumps(summary, indent=2, sort_keys=True, allow_nan=False) + "\n",
        folder / "summary.json",
    )
    atomic_write_text(demo_html(summary), folder / "index.html")
    say(f"report written to {folder / 'index.html'}")
    return summary


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as plain numbers and lists, tuples as lists and
    non-finite floats as ``None`` (JSON has no NaN)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
