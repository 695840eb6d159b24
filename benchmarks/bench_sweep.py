"""Benchmark: study throughput on Dask, 1 -> 2 local workers, and the per-task overhead.

A study of 16 ``hybrid-mpc`` runs (4 seeds of a 30 s generated V-cycle x 4 values of Q_m) runs
on a LocalCluster with 1 and then 2 single-threaded workers; throughput is runs per wall second.
The per-task overhead is the study's wall time per run minus the runs' own wall time
(``wall_s`` of each row), relative to a run: scheduling, serialisation and writing the row;
reported with and without the cluster's start-up (timed alone: start and stop, no runs).
Targets: 2 workers >= 1.7x the throughput of 1 on this 2-core machine (needs an otherwise idle
machine: the load average is printed), overhead <= 5 % of a run.

Run: ``python benchmarks/bench_sweep.py`` (writes ``results/bench/sweep.json``).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pandas as pd

from nrmm.studies import parse_study, run_study

STUDY = {
    "study": {"strategies": ["hybrid-mpc"]},
    "cycle": [{"type": "v", "duration_s": 30, "seeds": [1, 2, 3, 4]}],
    "grid": {"strategy.hybrid-mpc.q_m": [1.0, 3.0, 10.0, 30.0]},
}


def cluster_start_s(n_workers: int) -> float:
    """Wall seconds to start and stop a local cluster as the study does (no runs)."""
    from distributed import Client, LocalCluster

    start = time.perf_counter()
    with (
        LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster),
    ):
        pass  # fmt: skip
    return time.perf_counter() - start


def measure(n_workers: int) -> dict[str, float]:
    spec = parse_study(STUDY, "bench")
    startup = cluster_start_s(n_workers)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        outcome = run_study(spec, out, n_workers=n_workers, progress=False)
        wall = time.perf_counter() - start
        rows = pd.read_parquet(Path(out) / "results.parquet")
    assert outcome.failed == 0, rows["error"].tolist()
    run_wall = float(rows["wall_s"].sum())
    return {
        "workers": n_workers,
        "runs": len(rows),
        "wall_s": wall,
        "cluster_start_s": startup,
        "runs_per_s": len(rows) / wall,
        "mean_run_s": run_wall / len(rows),
        "overhead_per_run": (wall * n_workers - run_wall) / run_wall,
        "task_overhead_per_run": ((wall - startup) * n_workers - run_wall) / run_wall,
    }


def main() -> None:
    load = os.getloadavg()[0]
    one, two = measure(1), measure(2)
    result = {
        "load_average_1min": load,
        "one_worker": one,
        "two_workers": two,
        "speed_up": two["runs_per_s"] / one["runs_per_s"],
    }
    print(f"load average {load:.2f}")
    for r in (one, two):
        print(
            f"{r['workers']} worker(s): {r['runs']} runs in {r['wall_s']:.1f} s, "
            f"{r['runs_per_s']:.3f} runs/s, mean run {r['mean_run_s']:.2f} s, "
            f"overhead {100 * r['overhead_per_run']:.1f} % of a run with the cluster's "
            f"start-up ({r['cluster_start_s']:.1f} s), {100 * r['task_overhead_per_run']:.1f} % "
            "per task without it (target <= 5 %)"
        )
    print(f"speed-up 1 -> 2 workers: {result['speed_up']:.2f}x (target >= 1.7)")
    path = Path("results/bench/sweep.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
