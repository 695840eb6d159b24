"""Benchmark: fuzzy SoC observer step. Target: <= 25 µs per step for M = 30, so a 1 h,
100 Hz record (360 000 samples) is estimated in <= 10 s.

The model is the Panasonic 18650PF LMN of ``experiments/exp_lmn.py`` (M = 30, n = 5, inputs
SoC/current/relaxation; ``results/experiments/lmn/panasonic_lmn.json``) when present, else a
Γ5-shaped network with M = 30 fitted here on a synthetic cell. Input: ``--samples`` of a seeded
random current profile with the model's own free-run voltage plus 2 mV noise, from a wrong
initial SoC.

* ``estimate``: the whole :meth:`FuzzySocObserver.estimate` per sample (features, the
  precomputed data terms and the loop);
* ``step``: :func:`observer_step` alone, on precomputed terms;
* ``ekf``: the EKF baseline per sample (``panasonic_ecm2rc.json`` when present), for scale.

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

from nrmm.battery.estimation.fuzzy import FuzzySocObserver, observer_step

TARGET_US = 25.0
MODEL_DIR = Path("results/experiments/lmn")


def _best(fn, repeats: int) -> tuple[float, float]:
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall


def _model():
    from nrmm.battery.models.io import load_model

    path = MODEL_DIR / "panasonic_lmn.json"
    if path.exists():
        return load_model(path), str(path)
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.structures import GAMMA5, PartitionTerm

    structure = GAMMA5.with_changes(
        name="bench", partitions=(PartitionTerm("soc_counted", 0.6),), n_local_models=30
    )
    table = _table(None, 60000, 0.1, seed=5, capacity_Ah=2.9)
    return LmnCellModel(structure, relaxation_time_constant_s=30.0).fit(table), "synthetic"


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
    observer = FuzzySocObserver(model)
    n_steps = args.samples - model.network_.max_lag
    cpu_est, wall_est = _best(lambda: observer.estimate(table, soc_init=0.2), args.repeats)

    d = observer.design
    net, lag = model.network_, model.network_.max_lag
    frame = model.features(table)
    n_loop = min(20000, n_steps)
    x_u = net.exogenous_regressors(frame)[:n_loop]
    z = net.partition_matrix(frame)[lag : lag + n_loop]
    delta = np.diff(frame["soc_counted"].to_numpy(), prepend=0.0)[lag : lag + n_loop]
    log_terms, blend_terms = observer.step_terms(x_u, delta, z)
    y_norm = net.normalise("voltage_V", table["voltage_V"].to_numpy())
    x0 = np.r_[y_norm[lag - 1 :: -1][: d.n_output], np.full(d.soc_lags, 0.2)]
    y, d_k = y_norm[lag : lag + n_loop].tolist(), delta.tolist()

    def loop() -> None:  # the loop of FuzzySocObserver.estimate, on real data terms
        x = x0
        for j in range(n_loop):
            x, _ = observer_step(
                d, x, y[j], d_k[j], log_terms[j], blend_terms[j], x[d.soc_index] + d_k[j]
            )

    cpu_step, wall_step = _best(loop, args.repeats)
    rows = {
        "estimate": (1e6 * cpu_est / n_steps, 1e6 * wall_est / n_steps),
        "step": (1e6 * cpu_step / n_loop, 1e6 * wall_step / n_loop),
    }
    ekf_path = MODEL_DIR / "panasonic_ecm2rc.json"
    if ekf_path.exists():
        from nrmm.battery.estimation.ekf import EkfSocEstimator
        from nrmm.battery.models.io import load_model

        ekf = EkfSocEstimator(load_model(ekf_path))
        short = table.iloc[:20000]
        cpu_ekf, wall_ekf = _best(lambda: ekf.estimate(short, soc_init=0.2), 1)
        rows["ekf"] = (1e6 * cpu_ekf / len(short), 1e6 * wall_ekf / len(short))
    print(f"fuzzy observer, M = {model.network_.n_local_models}, n_x = {d.n_x} ({source})")
    print(f"{'what':10s} {'CPU µs/step':>12s} {'wall µs/step':>13s} {'target':>8s}")
    for name, (cpu, wall) in rows.items():
        target = f"{TARGET_US:.0f}" if name != "ekf" else "-"
        print(f"{name:10s} {cpu:12.2f} {wall:13.2f} {target:>8s}")
    hour = rows["estimate"][0] * 360_000 / 1e6
    print(f"1 h at 100 Hz (360 000 samples): {hour:.1f} CPU s (target 10 s)")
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
        "meets_target": bool(rows["estimate"][0] <= TARGET_US),
        "machine": platform.platform(),
        "python": platform.python_version(),
    }
    out.write_text(json.dumps(payload, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
