"""Benchmark: cycle detection (eq. 4.79-4.80) per 10 ms update, per detection, per forecast.

Feeds a generated operating session through
:class:`nrmm.control.forecast.cycle_detection.CycleDetector` and times every call in thread CPU time
(``time.thread_time``; other jobs share the machine):

* ``update``: all 10 ms updates, split into the 24 of 25 that only add to the block sum and the
  one per master sample that writes y_CD and runs the detection;
* ``detect_cycle`` alone on a full y_CD (``history_s`` = 680 s, 2720 master samples, 4 parts);
* ``forecast`` of the master's Z_CD: N_p = 100 steps × 8 points
  (:func:`nrmm.control.mpc.master.forecast_means`).

The first ``history_s`` of the session (y_CD filling up) are not timed. Prints a table and writes
``results/bench/cycle_detection.json``. Run:
``python benchmarks/bench_cycle_detection.py [--minutes 30] [--seed 3]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from nrmm.control.forecast.cycle_detection import CycleDetector, detect_cycle
from nrmm.control.mpc.master import MasterMpcParameters, forecast_means
from nrmm.control.mpc.master_model import prediction_steps
from nrmm.cycles import operating_session

DT = 0.01


def _stats_us(seconds: np.ndarray) -> dict:
    us = np.asarray(seconds) * 1e6
    return {
        "n": int(us.size),
        "mean_us": float(us.mean()),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }


def bench(minutes: float, seed: int) -> dict:
    load = operating_session(60.0 * minutes + 700.0, seed=seed)["load_power_W"].to_numpy()
    detector = CycleDetector()
    p = detector.params
    warm = round(p.history_s / DT)
    mp = MasterMpcParameters()
    steps = prediction_steps(mp.dt_s, mp.n_p, mp.horizon_s)
    offsets = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    update = np.empty(load.size - warm)
    forecast, detect = [], []
    clock = time.thread_time
    for k in range(load.size):
        start = clock()
        detector.update(k * DT, load[k])
        elapsed = clock() - start
        if k < warm:
            continue
        update[k - warm] = elapsed
        if (k + 1) % p.block == 0:
            start = clock()
            forecast_means(detector, offsets, steps, mp.forecast_points)
            forecast.append(clock() - start)
            y = detector.y_cd.copy()
            start = clock()
            detect_cycle(y, p)
            detect.append(clock() - start)
    master = (np.arange(warm, load.size) + 1) % p.block == 0
    return {
        "session": f"operating_session({60.0 * minutes + 700.0:g} s, seed={seed})",
        "timed_s": float((load.size - warm) * DT),
        "update_all": _stats_us(update),
        "update_block_sum_only": _stats_us(update[~master]),
        "update_with_detection": _stats_us(update[master]),
        "detect_cycle": _stats_us(np.asarray(detect)),
        "forecast_master_800_points": _stats_us(np.asarray(forecast)),
        "cpu_share_of_real_time": float(update.sum() / ((load.size - warm) * DT)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--out", default="results/bench/cycle_detection.json")
    args = parser.parse_args()
    result = bench(args.minutes, args.seed)
    print(f"{result['session']}, {result['timed_s']:.0f} s timed (thread CPU time)")
    print(f"{'call':34s} {'n':>8s} {'mean µs':>9s} {'p50 µs':>9s} {'p99 µs':>9s} {'max µs':>9s}")
    for name in (
        "update_all",
        "update_block_sum_only",
        "update_with_detection",
        "detect_cycle",
        "forecast_master_800_points",
    ):
        s = result[name]
        print(
            f"{name:34s} {s['n']:8d} {s['mean_us']:9.1f} {s['p50_us']:9.1f} "
            f"{s['p99_us']:9.1f} {s['max_us']:9.1f}"
        )
    print(
        f"CPU share of real time (updates incl. detection): {result['cpu_share_of_real_time']:.2%}"
    )
    payload = {"python": platform.python_version(), "machine": platform.machine(), **result}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
