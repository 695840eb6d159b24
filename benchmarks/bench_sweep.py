"""Benchmark: study throughput on Dask, 1 -> 2 local workers, and the per-task overhead.

A study of 16 ``hybrid-mpc`` runs (reference cycles 1-4 x 4 values of Q_m) runs on a
LocalCluster with 1 and then 2 single-threaded workers; throughput is runs per wall second.
The start-up (the cluster, and each worker's warm-up runs) is timed alone, without the study;
the speed-up is reported end to end and without the start-up (a cost per study, not per run).
The per-task overhead is the idle time of a worker between the end of one run and the start of
its next (from the rows' ``started_at_unix_s``, ``wall_s`` and ``worker_pid``): scheduling,
serialisation and the result's way back (the row is written by the client meanwhile). The idle
tail (the first worker done to the study's end: an imbalance of the runs' lengths, not a cost
per task) and the time to the first run are reported beside it.
Targets: 2 workers >= 1.7x the throughput of 1 on this 2-core machine (needs an otherwise idle
machine: the load average is printed), overhead <= 5 % of a run of reference cycle 1.

Each configuration runs ``--repeat`` times (default 3), interleaved; the medians are reported.
``--bare`` adds the control without Dask: the same runs in one plain process and split over two
side by side, each process warmed up first (what the cores cost each other).

Run: ``python benchmarks/bench_sweep.py`` (writes ``results/bench/sweep.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd

from nrmm.studies import parse_study, run_study
from nrmm.studies.execute import _Executor
from nrmm.studies.runner import warm_up_runs

STUDY = {
    "study": {"strategies": ["hybrid-mpc"]},
    "cycle": [{"reference": f"reference-{n}"} for n in (1, 2, 3, 4)],
    "grid": {"strategy.hybrid-mpc.q_m": [1.0, 3.0, 10.0, 30.0]},
}


def start_up_s(n_workers: int, spec) -> float:
    """Wall seconds to start, warm up and stop a local cluster as the study does (no runs)."""
    start = time.perf_counter()
    with _Executor(None, n_workers, warm_up_runs(spec.runs())):
        pass  # entering starts and warms the cluster, leaving stops it: that is what is timed
    return time.perf_counter() - start


def gaps_between_runs_s(rows: pd.DataFrame) -> np.ndarray:
    """Per worker process, the idle time from the end of one run to the start of its next:
    scheduling, serialisation, the result's way back and the next task's way out."""
    gaps = []
    for _, runs in rows.sort_values("started_at_unix_s").groupby("worker_pid"):
        start = runs["started_at_unix_s"].to_numpy()
        gaps.append(start[1:] - (start[:-1] + runs["wall_s"].to_numpy()[:-1]))
    return np.concatenate(gaps)


def measure(n_workers: int) -> dict[str, float]:
    spec = parse_study(STUDY, "bench")
    startup = start_up_s(n_workers, spec)
    with tempfile.TemporaryDirectory() as out:
        start, start_unix = time.perf_counter(), time.time()
        outcome = run_study(spec, out, n_workers=n_workers, progress=False)
        wall, end_unix = time.perf_counter() - start, time.time()
        rows = pd.read_parquet(Path(out) / "results.parquet")
    assert outcome.failed == 0, rows["error"].tolist()
    assert rows["worker_pid"].nunique() == n_workers
    reference_1_s = float(rows.loc[rows["cycle"] == "reference-1", "wall_s"].mean())
    task_overhead_s = float(gaps_between_runs_s(rows).mean())
    last_end = rows["started_at_unix_s"] + rows["wall_s"]
    return {
        "workers": n_workers,
        "runs": len(rows),
        "wall_s": wall,
        "start_up_s": startup,
        "runs_per_s": len(rows) / wall,
        "runs_per_s_after_start_up": len(rows) / (wall - startup),
        "mean_run_s": float(rows["wall_s"].mean()),
        "task_overhead_s": task_overhead_s,
        "reference_1_run_s": reference_1_s,
        "task_overhead_per_reference_1_run": task_overhead_s / reference_1_s,
        "until_first_run_s": float(rows["started_at_unix_s"].min() - start_unix),
        # the imbalance of the runs' lengths, and closing the cluster
        "idle_tail_s": float(end_unix - last_end.groupby(rows["worker_pid"]).max().min()),
    }


def _warm_then_time(runs: list) -> list[float]:
    """In a fresh process: one untimed warm-up run, then each run's wall time."""
    from nrmm.studies.runner import run_one

    run_one(runs[0])
    return [run_one(r)["wall_s"] for r in runs]


def bare_processes() -> dict[str, float]:
    """The control without Dask: the study's runs in one plain process, then split over two
    side by side (each warmed up first): how much two runs slow each other on the cores."""
    from concurrent.futures import ProcessPoolExecutor

    runs = parse_study(STUDY, "bench").runs()
    with ProcessPoolExecutor(1) as pool:
        alone = pool.submit(_warm_then_time, runs).result()
    with ProcessPoolExecutor(2) as pool:
        halves = [pool.submit(_warm_then_time, runs[k::2]) for k in (0, 1)]
        beside = [t for h in halves for t in h.result()]
    return {"mean_run_s_alone": float(np.mean(alone)), "mean_run_s_beside": float(np.mean(beside))}


def median_by_field(trials: list[dict[str, float]]) -> dict[str, float]:
    """Each field's median over the repeated trials of one configuration."""
    return {k: statistics.median(t[k] for t in trials) for k in trials[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="trials per worker count")
    parser.add_argument(
        "--bare", action="store_true", help="also time the runs in 1 and 2 plain processes"
    )
    args = parser.parse_args()
    load = os.getloadavg()[0]
    trials: dict[int, list[dict[str, float]]] = {1: [], 2: []}
    for _ in range(args.repeat):  # interleaved, so a drift of the machine hits both alike
        for n in trials:
            trials[n].append(measure(n))
    one, two = median_by_field(trials[1]), median_by_field(trials[2])
    pairs = zip(trials[1], trials[2], strict=True)
    speed_ups = [b["runs_per_s"] / a["runs_per_s"] for a, b in pairs]
    result = {
        "load_average_1min": load,
        "load_average_1min_after": os.getloadavg()[0],
        "repeat": args.repeat,
        "one_worker": one,
        "two_workers": two,
        "trials": trials,
        "speed_up": two["runs_per_s"] / one["runs_per_s"],
        "speed_up_after_start_up": two["runs_per_s_after_start_up"]
        / one["runs_per_s_after_start_up"],
        "speed_up_per_trial": speed_ups,
    }
    print(f"load average {load:.2f} before, {result['load_average_1min_after']:.2f} after")
    print(f"medians of {args.repeat} interleaved trials per worker count:")
    for r in (one, two):
        print(
            f"{r['workers']:.0f} worker(s): {r['runs']:.0f} runs in {r['wall_s']:.1f} s, "
            f"{r['runs_per_s']:.3f} runs/s, mean run {r['mean_run_s']:.2f} s; start-up "
            f"{r['start_up_s']:.1f} s (timed alone), {r['until_first_run_s']:.1f} s to the first "
            f"run, {r['idle_tail_s']:.1f} s from the first worker done to the end; "
            "per-task overhead "
            f"{1000 * r['task_overhead_s']:.1f} ms between runs, "
            f"{100 * r['task_overhead_per_reference_1_run']:.2f} % of a run of reference cycle 1 "
            f"({r['reference_1_run_s']:.2f} s; target <= 5 %)"
        )
    print(
        f"speed-up 1 -> 2 workers: {result['speed_up']:.2f}x end to end (trials "
        f"{', '.join(f'{x:.2f}' for x in speed_ups)}), "
        f"{result['speed_up_after_start_up']:.2f}x after the start-up (target >= 1.7)"
    )
    if args.bare:
        result["bare"] = bare = bare_processes()
        print(
            f"without Dask: a run takes {bare['mean_run_s_alone']:.2f} s alone and "
            f"{bare['mean_run_s_beside']:.2f} s beside a second process "
            f"({100 * (bare['mean_run_s_beside'] / bare['mean_run_s_alone'] - 1):+.1f} %)"
        )
    path = Path("results/bench/sweep.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
