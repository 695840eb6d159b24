"""Benchmark: the fuzzy SoC observer's streaming ``step()``. Target: <= 25 µs per step for
M = 30, so a 1 h, 100 Hz record (360 000 samples) is estimated in <= 10 s.

The model is the Panasonic 18650PF preset LMN of ``experiments/exp_soc.py`` (M = 30, no output
feedback; inputs the C/20 OCV curve at the SoC, the current, the current low-passed at 3, 30,
300 s and the knee products; ``results/experiments/soc/panasonic_lmn_final.json``) when
present, else one with the preset's structure fitted here on a synthetic cell. Input:
``--samples`` of a seeded random current profile with the model's own free-run voltage plus
2 mV noise, from a wrong initial SoC.

* ``step``: :meth:`FuzzySocObserver.step` called from Python once per sample, as a BMS loop
  would (the features, the filter step and the ``SocEstimate`` it returns);
* ``estimate``: :meth:`FuzzySocObserver.estimate` per sample (the same compiled step looped
  over the table);
* ``ekf``: the EKF baseline's ``step`` per sample (``panasonic_ecm2rc_final.json`` when present),
  for scale.

CPU seconds of this process (``time.process_time``; BLAS single-threaded), best of
``--repeats``; wall seconds beside. Prints a table, writes ``results/bench/observer.json``.
Run: ``python benchmarks/bench_observer.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd

from nrmm.battery.estimation.base import estimate_by_steps
from nrmm.battery.estimation.fuzzy import FuzzySocObserver, ProcessNoise

TARGET_US = 25.0
MODEL_DIR = Path("results/experiments/soc")


def _best(fn, repeats: int) -> tuple[float, float]:
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall


def _model():
    from nrmm.battery.models.io import load_model

    path = MODEL_DIR / "panasonic_lmn_final.json"
    if path.exists():
        return load_model(path), str(path)
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.structures import PANASONIC_18650PF, PartitionTerm

    structure = PANASONIC_18650PF.with_changes(
        name="bench", partitions=(PartitionTerm("soc_counted", 0.6),)
    )
    table = _table(None, 60000, 0.1, seed=5, capacity_Ah=2.9)
    return LmnCellModel(structure, refine_iterations=0).fit(table), "synthetic"


def _table(model, n: int, dt_s: float, seed: int, capacity_Ah: float) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    current = np.repeat(rng.uniform(-2.0 * capacity_Ah, capacity_Ah, n // 50 + 1), 50)[:n]
    soc = 0.9 + np.cumsum(current) * dt_s / 3600.0 / capacity_Ah
    table = pd.DataFrame(
        {
            "time_s": np.arange(n) * dt_s,
            "current_A": current,
            "voltage_V": 3.2 + 0.9 * soc + 0.03 * current,
            "temperature_degC": 25.0,
            "soc": soc,
        }
    )
    table.attrs["capacity_Ah"] = capacity_Ah
    if model is not None:
        table["voltage_V"] = model.simulate(table) + rng.normal(0.0, 2e-3, n)
    return table


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    model, source = _model()
    table = _table(model, args.samples, model.network_.dt_s, seed=1, capacity_Ah=model.capacity_Ah_)
    observer = FuzzySocObserver(model, ProcessNoise(soc=1e-10), 1e-4)
    observer.estimate(
        table.iloc[:100], soc_init=0.2
    )  # compile (cached on disk after the first run)
    cpu_est, wall_est = _best(lambda: observer.estimate(table, soc_init=0.2), args.repeats)
    n_step = min(50_000, args.samples)
    short = table.iloc[:n_step]
    cpu_step, wall_step = _best(lambda: estimate_by_steps(observer, short, 0.2), args.repeats)
    rows = {
        "step": (1e6 * cpu_step / n_step, 1e6 * wall_step / n_step),
        "estimate": (1e6 * cpu_est / args.samples, 1e6 * wall_est / args.samples),
    }
    ekf_path = MODEL_DIR / "panasonic_ecm2rc_final.json"
    if ekf_path.exists():
        from nrmm.battery.estimation.ekf import EkfSocEstimator
        from nrmm.battery.models.io import load_model

        ekf = EkfSocEstimator(load_model(ekf_path))
        few = table.iloc[:20000]
        cpu_ekf, wall_ekf = _best(lambda: ekf.estimate(few, soc_init=0.2), 1)
        rows["ekf step"] = (1e6 * cpu_ekf / len(few), 1e6 * wall_ekf / len(few))
    d = observer.design
    print(f"fuzzy observer, M = {model.network_.n_local_models}, n_x = {d.n_x} ({source})")
    print(f"{'what':10s} {'CPU µs/step':>12s} {'wall µs/step':>13s} {'target':>8s}")
    for name, (cpu, wall) in rows.items():
        target = f"{TARGET_US:.0f}" if name == "step" else "-"
        print(f"{name:10s} {cpu:12.2f} {wall:13.2f} {target:>8s}")
    hour = rows["step"][0] * 360_000 / 1e6
    print(f"1 h at 100 Hz (360 000 samples) by step(): {hour:.1f} CPU s (target 10 s)")
    out = Path("results/bench/observer.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "model": source,
        "n_local_models": model.network_.n_local_models,
        "n_x": d.n_x,
        "samples": args.samples,
        "target_us_per_step": TARGET_US,
        "us_per_step_cpu": {k: v[0] for k, v in rows.items()},
        "us_per_step_wall": {k: v[1] for k, v in rows.items()},
        "one_hour_100hz_cpu_s": hour,
        "meets_target": bool(rows["step"][0] <= TARGET_US),
        "machine": platform.platform(),
        "python": platform.python_version(),
    }
    out.write_text(json.dumps(payload, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
