"""Benchmark: LMN speed. Targets: simulate Γ5 (M = 30) >= 300 000 samples/s on one
core; LOLIMOT to M = 30 on 10⁶ samples <= 120 s. PyBaMM SPMe on the same current profile for
the ratio.

* ``simulate``: the free run of a Γ5 model with 30 local models, one hour of the lab's SoC
  validation signal at 100 Hz (360 000 samples), features included; best of ``--repeats``.
* ``pybamm``: the virtual cell (SPMe, :class:`nrmm.lab.VirtualCell`) on the first
  ``--pybamm-seconds`` of the same current (model build included, as ``bench_lab.py``).
* ``lolimot``: Γ5 to M = 30 on 10⁶ samples of the lab's random excitation (5 temperatures).

Prints a table and writes ``results/bench/lmn.json``. Run: ``python benchmarks/bench_lmn.py``.
BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1``): one core, as the target says. The
figures are CPU seconds of this process (``time.process_time``), the one-core cost that does not
depend on what else shares the machine; wall seconds are recorded beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.structures import GAMMA5

SIMULATE_TARGET = 300_000.0
LOLIMOT_TARGET_S = 120.0


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best CPU seconds (this process: the one-core figure) and best wall seconds."""
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pybamm-seconds", type=float, default=300.0)
    parser.add_argument("--samples", type=int, default=1_000_000)
    parser.add_argument("--out", default="results/bench/lmn.json")
    args = parser.parse_args()

    from nrmm.lab import LfpCellConfig, VirtualCell, run_signal

    temps = (15.0, 20.0, 25.0, 30.0, 35.0)
    runs = [
        run_signal("random", temperature_degC=t, seed=100 + k, duration_s=2000.0)
        for k, t in zip(range(1, 10, 2), temps, strict=True)
    ]
    n_each = args.samples // len(runs)
    train = [r.iloc[:n_each].copy() for r in runs]
    for part, run in zip(train, runs, strict=True):
        part.attrs = dict(run.attrs)
    c0, w0 = time.process_time(), time.perf_counter()
    model = LmnCellModel(GAMMA5, dt_s=0.01, relaxation_time_constant_s=30.0).fit(train)
    lolimot_s, lolimot_wall_s = time.process_time() - c0, time.perf_counter() - w0
    n_train = int(sum(len(t) for t in train))

    profile = run_signal("soc-validation", temperature_degC=25.0, seed=0).iloc[:360_000]
    sim_s, sim_wall_s = _best(lambda: model.simulate(profile), args.repeats)
    rate = len(profile) / sim_s

    n_py = int(args.pybamm_seconds / 0.01)
    current = profile["current_A"].to_numpy()[:n_py]
    c0, w0 = time.process_time(), time.perf_counter()
    VirtualCell(
        LfpCellConfig(model="spme"), initial_soc=float(profile["soc"].iloc[0])
    ).apply_current(current, 0.01)
    pybamm_s, pybamm_wall_s = time.process_time() - c0, time.perf_counter() - w0
    pybamm_rate = n_py / pybamm_s

    result = {
        "machine": platform.processor() or platform.machine(),
        "simulate": {
            "structure": "gamma5",
            "n_local_models": model.network_.n_local_models,
            "samples": len(profile),
            "cpu_s": sim_s,
            "wall_s": sim_wall_s,
            "samples_per_s": rate,
            "target_samples_per_s": SIMULATE_TARGET,
            "meets_target": rate >= SIMULATE_TARGET,
        },
        "pybamm_spme": {
            "samples": n_py,
            "cpu_s": pybamm_s,
            "wall_s": pybamm_wall_s,
            "samples_per_s": pybamm_rate,
        },
        "ratio_lmn_over_pybamm": rate / pybamm_rate,
        "lolimot": {
            "samples": n_train,
            "n_local_models": model.network_.n_local_models,
            "cpu_s": lolimot_s,
            "wall_s": lolimot_wall_s,
            "target_s": LOLIMOT_TARGET_S,
            "meets_target": lolimot_s <= LOLIMOT_TARGET_S,
            "free_run_rmse_V": model.history_[-1]["free_run_rmse_V"],
        },
    }
    print(f"{'what':34s} {'figure':>16s} {'target':>12s}")
    print(f"{'simulate Γ5 M=30, samples/s':34s} {rate:16,.0f} {SIMULATE_TARGET:12,.0f}")
    print(f"{'PyBaMM SPMe same profile, samples/s':34s} {pybamm_rate:16,.0f} {'':>12s}")
    print(f"{'ratio LMN / SPMe':34s} {rate / pybamm_rate:16,.0f} {'':>12s}")
    print(
        f"{f'LOLIMOT to M=30 on {n_train:,} samples, s':34s} {lolimot_s:16.1f} "
        f"{LOLIMOT_TARGET_S:12.0f}"
    )
    print(
        f"(CPU seconds; wall: simulate {sim_wall_s:.2f} s, SPMe {pybamm_wall_s:.1f} s, "
        f"LOLIMOT {lolimot_wall_s:.1f} s)"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
