"""Running a study on Dask: one task per run, rows written as they finish, resumable.

By default a :class:`distributed.LocalCluster` with one single-threaded worker process per core
(on the loopback interface, without the dashboard); ``scheduler="tcp://host:8786"`` runs the same
study on an existing cluster (started with ``dask scheduler`` and ``dask worker ADDRESS`` on the
machines; every worker needs ``nrmm`` installed and the study's cycle files at the same path);
``scheduler="serial"`` runs in this process, one run after the other.

The output folder holds ``rows/RUN_ID.json`` (one per finished run, written atomically), the
table ``results.parquet`` (rewritten atomically from the rows after every finished run) and
``study.json`` (the study's runs). A rerun skips every run whose row exists; an interrupt
(Ctrl-C) loses only the runs in progress. A worker that dies (killed, out of memory) is
restarted by its nanny and its run is tried again on a live worker; a run that takes its
worker down every time it is tried (``distributed.scheduler.allowed-failures``, default 3
retries) is recorded as failed with ``KilledWorker`` as its error, and the study goes on.

Each worker first runs a short run of every strategy of the study (a Dask worker plugin, so a
worker that joins or is restarted later does too): a fresh process spends about 2 s importing
SciPy and loading numba's cached code, which is then part of the start-up, not of a run.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from distributed.diagnostics.plugin import WorkerPlugin

from nrmm.studies.runner import row_header, run_one, warm_up_runs
from nrmm.studies.spec import RunSpec, StudySpec

__all__ = ["StudyOutcome", "read_rows", "run_study"]

TABLE = "results.parquet"
_WARM_UP = "nrmm-warm-up"  # the worker plugin's name on the cluster


@dataclass(frozen=True)
class StudyOutcome:
    """What :func:`run_study` did."""

    done: int
    skipped: int
    failed: int
    table_path: Path

    def as_dict(self) -> dict[str, Any]:
        return {
            "done": self.done,
            "skipped": self.skipped,
            "failed": self.failed,
            "table": str(self.table_path),
        }


def run_study(
    spec: StudySpec,
    out: str | Path,
    scheduler: str | None = None,
    n_workers: int | None = None,
    progress: bool = True,
    task: Callable[[RunSpec], dict[str, Any]] = run_one,
) -> StudyOutcome:
    """Run every run of ``spec`` that ``out`` has no row for; see the module docstring.

    ``task`` is the function run per run (:func:`nrmm.studies.runner.run_one`; tests pass
    others).
    """
    folder = Path(out)
    rows = read_rows(folder)
    runs = spec.runs()
    todo = _longest_first([r for r in runs if r.run_id not in rows])
    counts = {"done": 0, "failed": 0}
    warm_up = warm_up_runs(todo) if task is run_one else []
    # the executor connects (and warms up) before anything is written
    with _Executor(scheduler, n_workers if todo else 0, warm_up) as executor:
        rows_dir = folder / "rows"
        rows_dir.mkdir(parents=True, exist_ok=True)
        _write_json(folder / "study.json", _study_record(spec, runs))
        bar = _progress(len(todo), progress)
        try:
            for row in executor.map(task, todo):
                _write_json(rows_dir / f"{row['run_id']}.json", row)
                rows[row["run_id"]] = row
                _write_table(folder, rows)
                counts["failed" if row.get("error") else "done"] += 1
                bar.update(1)
        finally:
            bar.close()
            _write_table(folder, rows)
    return StudyOutcome(counts["done"], len(runs) - len(todo), counts["failed"], folder / TABLE)


def read_rows(folder: str | Path) -> dict[str, dict[str, Any]]:
    """The finished rows of a study folder, by run id (unreadable row files are skipped)."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted((Path(folder) / "rows").glob("*.json")):
        try:
            row = json.loads(path.read_text())
        except (OSError, ValueError):
            continue  # an interrupted write leaves only a .tmp file; anything else: rerun it
        out[str(row.get("run_id", path.stem))] = row
    return out


def _longest_first(runs: list[RunSpec]) -> list[RunSpec]:
    """The runs by simulated length, longest (and files, of unknown length) first: the workers
    then finish together instead of one waiting for another's long last run."""

    def length(run: RunSpec) -> float:
        known = run.cycle.duration_s_known
        return math.inf if known is None else known * run.repetitions

    return sorted(runs, key=length, reverse=True)  # stable: the study's order among equals


# -- execution -------------------------------------------------------------------------------
class _Executor:
    """Where the runs go: this process (``"serial"``), a new local cluster (``None``; no
    cluster at all for 0 workers) or an existing scheduler (an address)."""

    def __init__(
        self, scheduler: str | None, n_workers: int | None, warm_up: Sequence[RunSpec] = ()
    ) -> None:
        self.scheduler, self.n_workers, self.warm_up = scheduler, n_workers, list(warm_up)
        self.client: Any = None
        self.cluster: Any = None

    def __enter__(self) -> _Executor:
        if self.scheduler == "serial" or self.n_workers == 0:
            return self
        from distributed import Client, LocalCluster

        if self.scheduler is None:
            import dask

            # one run per worker at a time, none queued behind it: a worker that dies then
            # takes only its own run's retry count up, never an innocent neighbour's
            with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
                self.cluster = LocalCluster(
                    n_workers=self.n_workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
        try:
            self.client = Client(self.cluster or self.scheduler, timeout="10s")
        except OSError as exc:
            self.__exit__()
            raise ValueError(f"--scheduler {self.scheduler}: cannot connect ({exc})") from exc
        if self.warm_up:
            self.client.register_plugin(_WarmUp(self.warm_up), name=_WARM_UP)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            if self.warm_up and self.cluster is None:  # an existing cluster outlives the study
                with contextlib.suppress(Exception):  # gone already: nothing to take back
                    self.client.unregister_worker_plugin(_WARM_UP)
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def map(
        self, task: Callable[[RunSpec], dict[str, Any]], runs: list[RunSpec]
    ) -> Iterable[dict[str, Any]]:
        """The rows of ``runs`` in the order they finish."""
        if self.client is None:
            yield from (task(run) for run in runs)
            return
        from distributed import KilledWorker, as_completed

        by_key = {f"nrmm-run-{r.run_id}": r for r in runs}
        futures = [self.client.submit(task, r, key=key) for key, r in by_key.items()]
        for future in as_completed(futures):
            try:
                yield future.result()
            except KilledWorker as exc:  # the run took its worker down each time it was tried
                yield _failed_row(by_key[future.key], f"KilledWorker: {exc}")


class _WarmUp(WorkerPlugin):
    """Dask worker plugin: the warm-up runs, once per worker process, before its first task."""

    def __init__(self, runs: list[RunSpec]) -> None:
        self.runs = runs

    async def setup(self, worker: Any) -> None:
        # in a thread: the worker's event loop keeps answering the scheduler meanwhile (a
        # blocked loop misses heartbeats on a loaded machine); the worker awaits it before
        # its first task
        await asyncio.to_thread(self._warm)

    def _warm(self) -> None:
        for run in self.runs:
            run_one(run)  # never raises: a run that fails here fails again, and is recorded


def _failed_row(run: RunSpec, error: str) -> dict[str, Any]:
    """The row of a run that ended without a result of its own (its worker died)."""
    return {**row_header(run), "error": error}


def _progress(total: int, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="runs", unit="run", disable=not enabled or total == 0)


# -- files -----------------------------------------------------------------------------------
def _write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def _write_table(folder: Path, rows: dict[str, dict[str, Any]]) -> None:
    table = pd.DataFrame(list(rows.values()))
    if "traceback" in table.columns:
        table = table.drop(columns="traceback")
    tmp = folder / (TABLE + ".tmp")
    table.to_parquet(tmp, index=False)
    os.replace(tmp, folder / TABLE)


def _study_record(spec: StudySpec, runs: list[RunSpec]) -> dict[str, Any]:
    return {
        "source": spec.source,
        "strategies": list(spec.strategies),
        "parameter_paths": list(spec.parameter_paths),
        "soc_value_g": spec.soc_value_g,
        "runs": [
            {"run_id": r.run_id, "machine": r.machine.label, "cycle": r.cycle.label,
             "strategy": r.strategy, "parameters": r.parameters}
            for r in runs
        ],
    }  # fmt: skip
