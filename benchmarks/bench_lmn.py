"""Benchmark: LMN speed. Targets: free run of Γ5 (M = 30) >= 3 000 000 samples/s on one core;
the Panasonic preset (LOLIMOT + output-error refinement) on the 12 Cycle_1..4 files within
600 CPU seconds.

* ``simulate``: the free run of a network of Γ5's structure with 30 local models (hysteresis 2 ×
  temperature 3 × SoC 5 partitions, parameters drawn at random and projected onto the stability
  bound: the speed does not depend on their values) on three copies of the 10 °C Panasonic NN
  record (422 358 samples at 0.1 s); with the features (SoC, relaxation input, hysteresis) and
  without (the network alone); best of ``--repeats``.
* ``panasonic-fit``: ``LmnCellModel("panasonic18650pf")`` with its defaults (stability bound,
  refinement) on the Cycle_1..4 records at 0, 10, 25 °C (``--skip-fit`` leaves it out).

Prints a table and writes ``results/bench/lmn.json``. Run: ``python benchmarks/bench_lmn.py``.
BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1``): one core, as the target says. The
figures are CPU seconds of this process (``time.process_time``), the one-core cost that does not
depend on what else shares the machine; wall seconds and the load average are recorded beside.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.lmn import LocalModelNetwork
from nrmm.battery.models.stability import default_stability_bound, project_theta
from nrmm.battery.models.structures import GAMMA5, PANASONIC_18650PF
from nrmm.signals import read_measurement

SIMULATE_TARGET = 3_000_000.0
FIT_TARGET_S = 600.0
PANASONIC = Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
CAPACITY_AH, DT_S, TAU_S = 2.794, 0.1, 38.1


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best CPU seconds (this process: the one-core figure) and best wall seconds."""
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall


def _records(temp: str, name: str) -> list[pd.DataFrame]:
    (path,) = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    table = read_measurement(path, capacity_Ah=CAPACITY_AH)
    return prepare_records(table, DT_S, max_gap_s=120.0)


def _gamma5_model() -> LmnCellModel:
    """A fitted-shape Γ5 model: 30 local models, random parameters under the bound."""
    lower, upper = [], []
    for h, t, q in itertools.product(range(2), range(3), range(5)):
        lower.append([q / 5, h / 2, t / 3])
        upper.append([(q + 1) / 5, (h + 1) / 2, (t + 1) / 3])
    p = GAMMA5.output_order + sum(t.order + 1 for t in GAMMA5.inputs) + 1
    rng = np.random.default_rng(0)
    theta = project_theta(rng.normal(0.0, 1.0, (30, p)), 5, default_stability_bound(DT_S))
    scalers = {
        "voltage_V": (2.5, 4.2),
        "soc_counted": (0.0, 1.0),
        "current_A": (-20.0, 10.0),
        "relax_A": (-10.0, 10.0),
        "hyst": (-1.0, 1.0),
        "temperature_degC": (0.0, 40.0),
    }
    net = LocalModelNetwork(
        GAMMA5.inputs,
        [t.column for t in GAMMA5.partitions],
        [t.k_sigma for t in GAMMA5.partitions],
        GAMMA5.output_order,
        scalers,
        np.array(lower),
        np.array(upper),
        theta,
        DT_S,
    )
    return LmnCellModel.from_parts(net, GAMMA5, CAPACITY_AH, TAU_S, 0.99)


def bench_simulate(repeats: int) -> dict:
    (record,) = _records("10degC", "NN")
    table = pd.concat([record] * 3, ignore_index=True)
    table["time_s"] = np.arange(len(table)) * DT_S
    table.attrs = dict(record.attrs)
    model = _gamma5_model()
    features = model.features(table)
    model.simulate(table)  # compile
    with_features, wall_f = _best(lambda: model.simulate(table), repeats)
    network_only, wall_n = _best(lambda: model.network_.simulate(features), repeats)
    n = len(table)
    return {
        "structure": "gamma5",
        "n_local_models": 30,
        "samples": n,
        "network_cpu_s": network_only,
        "network_wall_s": wall_n,
        "network_samples_per_s": n / network_only,
        "with_features_cpu_s": with_features,
        "with_features_wall_s": wall_f,
        "with_features_samples_per_s": n / with_features,
        "target_samples_per_s": SIMULATE_TARGET,
        "meets_target": n / network_only >= SIMULATE_TARGET,
    }


def bench_fit() -> dict:
    temps = ("25degC", "10degC", "0degC")
    names = ("Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4")
    train = [r for t in temps for name in names for r in _records(t, name)]
    c0, w0 = time.process_time(), time.perf_counter()
    model = LmnCellModel(
        PANASONIC_18650PF, dt_s=DT_S, capacity_Ah=CAPACITY_AH, relaxation_time_constant_s=TAU_S
    ).fit(train)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return {
        "samples": int(sum(len(r) for r in train)),
        "cpu_s": cpu,
        "wall_s": wall,
        "lolimot_cpu_s": model.fit_cpu_s_["lolimot"],
        "refinement_cpu_s": model.fit_cpu_s_["refinement"],
        "refinement_iterations": len(model.refinement_) - 1,
        "target_s": FIT_TARGET_S,
        "meets_target": cpu <= FIT_TARGET_S,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-fit", action="store_true")
    parser.add_argument("--out", default="results/bench/lmn.json")
    args = parser.parse_args()
    result: dict = {"machine": platform.processor() or platform.machine()}
    result["load_average_start"] = os.getloadavg()
    result["simulate"] = sim = bench_simulate(args.repeats)
    print(f"{'what':44s} {'figure':>14s} {'target':>12s}")
    print(
        f"{'free run Γ5 M=30 (network), samples/s':44s} {sim['network_samples_per_s']:14,.0f} "
        f"{SIMULATE_TARGET:12,.0f}"
    )
    print(
        f"{'free run Γ5 M=30 with features, samples/s':44s} "
        f"{sim['with_features_samples_per_s']:14,.0f}"
    )
    if not args.skip_fit:
        result["panasonic_fit"] = fit = bench_fit()
        label = f"preset fit + refinement, {fit['samples']:,} samples, CPU s"
        print(f"{label:44s} {fit['cpu_s']:14.1f} {FIT_TARGET_S:12.0f}")
        print(
            f"  (LOLIMOT {fit['lolimot_cpu_s']:.1f} s, refinement {fit['refinement_cpu_s']:.1f} s "
            f"in {fit['refinement_iterations']} iterations; wall {fit['wall_s']:.0f} s)"
        )
    result["load_average_end"] = os.getloadavg()
    print(f"load average (1, 5, 15 min) at the end: {result['load_average_end']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
