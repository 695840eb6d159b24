"""One run of a study, as a task: its configuration in, its summary row out (never raises).

The row holds every field of the run's summary (:func:`nrmm.simulation.summarize_repetitions`),
the parameters by path, the run's id (the hash of its configuration), the code version, the
SoC-corrected fuel, the CPU and wall time, when and in which process it started, and ``error``
(empty unless the run failed: a failed run is recorded, not retried, and does not stop the
study).
"""

from __future__ import annotations

import math
import os
import time
import traceback
from typing import Any

from nrmm.studies.spec import RunSpec, machine_mapping

__all__ = ["code_version", "run_one", "soc_corrected_fuel_g", "warm_up_runs"]

WARM_UP_CYCLE_S = 10.0  # long enough to call every compiled kernel of a strategy once


def code_version() -> str:
    """``nrmm``'s package version and, when run from a git checkout, its commit."""
    from importlib.metadata import PackageNotFoundError, version
    from pathlib import Path

    try:
        text = version("nrmm")
    except PackageNotFoundError:
        text = "unknown"
    head = Path(__file__).resolve().parents[3] / ".git"
    try:
        ref = (head / "HEAD").read_text().strip()
        if ref.startswith("ref: "):
            ref = (head / ref.removeprefix("ref: ")).read_text().strip()
        text += f"+{ref[:10]}"
    except OSError:
        pass  # not a checkout (an installed package, or a worktree's .git file)
    return text


def soc_corrected_fuel_g(fuel_g: float, delta_soc: float, soc_value_g: float) -> float:
    """Fuel at equal SoC: ``fuel − λ ΔSoC`` (a run that ended higher spent fuel charging)."""
    if not math.isfinite(delta_soc):  # a conventional machine has no battery
        return fuel_g
    return fuel_g - soc_value_g * delta_soc


def row_header(run: RunSpec) -> dict[str, Any]:
    """The columns of ``run``'s row that describe it (id, cycle, strategy, parameters)."""
    return {
        "run_id": run.run_id,
        "machine": run.machine.label,
        "cycle": run.cycle.label,
        "strategy": run.strategy,
        "repetitions": run.repetitions,
        "code_version": code_version(),
        **{f"param:{k}": _plain(v) for k, v in run.parameters.items()},
    }


def run_one(run: RunSpec) -> dict[str, Any]:
    """Simulate ``run``; its summary row (with ``error`` set instead of raising)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    row = row_header(run)
    row["started_at_unix_s"], row["worker_pid"] = time.time(), os.getpid()  # the study's timeline
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        row.update(_simulate(run))
        row["fuel_corrected_g"] = soc_corrected_fuel_g(
            row["fuel_g"], row.get("delta_soc", math.nan), run.soc_value_g
        )
        row["error"] = ""
    except Exception as exc:  # a failed run is a result of the study, not its end
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=8)
    row["wall_s"] = time.perf_counter() - wall
    row["cpu_s"] = time.process_time() - cpu
    return row


def warm_up_runs(runs: list[RunSpec]) -> list[RunSpec]:
    """One short run per strategy of ``runs``, on the first run's machine: what a fresh worker
    runs before its first real run, so that SciPy's imports and the loading of numba's cached
    machine code (about 2 s here) are not counted in, and do not slow, any run of the study."""
    from nrmm.studies.spec import CycleSpec

    if not runs:
        return []
    first, cycle = runs[0], CycleSpec("generated", "v", WARM_UP_CYCLE_S, 0)
    strategies = dict.fromkeys(r.strategy for r in runs)
    return [RunSpec(cycle, s, {}, 1, first.soc_value_g, first.machine) for s in strategies]


def _simulate(run: RunSpec) -> dict[str, Any]:
    from nrmm.control.registry import make_strategy
    from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
    from nrmm.powertrain.parameters import config_from_mapping
    from nrmm.simulation import simulate

    config = config_from_mapping(
        machine_mapping(run), f"run {run.run_id}", base_dir=run.machine.base_dir
    )
    cycle = run.cycle.load()
    params = dict(run.strategy_parameters)
    if run.strategy == "conventional":
        plant: Any = ConventionalPlant(config)
    else:
        plant = ParallelHybridPlant(config)
    if run.strategy == "hybrid-mpc":
        params.setdefault("config", config)
        params.setdefault("cycle", cycle)
    if run.strategy == "dp":
        params.update(plant=plant, cycle=cycle, n_repeats=run.repetitions)
    strategy = make_strategy(run.strategy, **params)
    result = simulate(cycle, strategy, plant, n_repeats=run.repetitions)
    summary = {k: _plain(v) for k, v in result.summary.items()}
    summary["simulated_s"] = float(len(result.table) * config.dt_s)
    return summary


def _plain(value: Any) -> Any:
    """Summary values as plain Python scalars (Parquet- and JSON-friendly)."""
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, dict | list | tuple):
        return str(value)
    return value
