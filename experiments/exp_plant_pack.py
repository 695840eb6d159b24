"""Experiment: the LMN plant pack against the series-resistance pack on the reference cycles.

For reference cycles 1 and 3, strategies ``hybrid-rule`` and ``hybrid-mpc``, and three packs:
``ecm`` (the series-resistance pack of the built-in tables, the controllers' own model),
``ecm-lmn-tables`` (the same series-resistance pack on the V0/R tables extracted from the shipped
virtual-cell LMN: that cell without mismatch) and ``lmn`` (the default: the LMN in the plant,
its extracted tables in the controllers, the mismatch): ``nrmm simulate`` in this process, one
repetition, the EMS on the true SoC (``--soc-source true``: the packs, not the BMS, compared),
then fuel, final SoC, the time outside the SoC/current/voltage limits and beyond the pack's
power, the hottest cell, the largest current, the voltage range, how far the controllers'
model (``V_0 + R I``) is off the plant's voltage (overall and per cell in bands of the pack
current), and wall and CPU seconds per simulated second.

Writes ``results/experiments/plant_pack/runs.json`` and prints a table; no results page.
Run: ``python experiments/exp_plant_pack.py [--cycles 1 3] [--strategies hybrid-rule hybrid-mpc]``.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import itertools
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores: threaded BLAS only spins

import numpy as np
import pandas as pd

OUT = Path("results/experiments/plant_pack")
LIMITS = (
    "time_soc_outside_s",
    "time_current_outside_s",
    "time_voltage_outside_s",
    "time_battery_power_limited_s",
)


PACKS = ("ecm", "ecm-lmn-tables", "lmn")


def lmn_tables_machine() -> Path:
    """A machine file whose ECM pack runs on the shipped LMN's extracted tables (as CSV): the
    same cell as the ``lmn`` pack, without the plant-model mismatch."""
    from nrmm.powertrain.lmn_pack import (
        DEFAULT_CELL_MODEL,
        load_cell_model,
        pack_controller_tables,
    )
    from nrmm.powertrain.map_files import write_cell_table_files
    from nrmm.powertrain.parameters import BatteryParameters

    # without the connections: the ECM pack folds the machine's connection resistance in itself
    cell = pack_controller_tables(load_cell_model(DEFAULT_CELL_MODEL), BatteryParameters(), 0.0)
    folder = OUT / "lmn_tables"
    folder.mkdir(parents=True, exist_ok=True)
    write_cell_table_files(cell, folder / "ocv.csv", folder / "resistance.csv")
    machine = folder / "machine.toml"
    machine.write_text(
        '[battery]\npack_model = "ecm"\ncell_ocv_file = "ocv.csv"\n'
        'cell_resistance_file = "resistance.csv"\n'
    )
    return machine


def run_one(cycle: int, strategy: str, pack: str) -> dict:
    import shutil

    from nrmm.cli.main import main

    folder = OUT / f"ref{cycle}_{strategy}_{pack}"
    shutil.rmtree(folder, ignore_errors=True)  # a run folder with this run would be reused
    args = ["simulate", "--cycle", f"reference-{cycle}", "--strategy", strategy]
    if pack == "ecm-lmn-tables":
        args += ["--machine", str(lmn_tables_machine())]
    else:
        args += ["--pack", pack]
    args += ["--soc-source", "true", "--out", str(folder), "--json"]
    text = io.StringIO()
    cpu = time.process_time()
    with contextlib.redirect_stdout(text):
        status = main(args)
    cpu_s = time.process_time() - cpu
    if status != 0:
        raise RuntimeError(f"nrmm {' '.join(args)} failed ({status}): {text.getvalue()[-500:]}")
    summary = json.loads(text.getvalue().strip().splitlines()[-1])
    table = pd.read_parquet(
        folder / "results.parquet", columns=["soc", "battery_degC", "current_A", "voltage_V"]
    )
    duration = summary["duration_s"]
    error = controller_voltage_error_V(table, pack)
    return {
        "cycle": cycle,
        "strategy": strategy,
        "pack": pack,
        "fuel_g": summary["fuel_g"],
        "final_soc": float(table["soc"].iloc[-1]),
        "delta_soc": summary["delta_soc"],
        **{k: summary[k] for k in LIMITS},
        "battery_max_degC": float(table["battery_degC"].max()),
        "current_abs_max_A": float(table["current_A"].abs().max()),
        "voltage_min_V": float(table["voltage_V"].min()),
        "voltage_max_V": float(table["voltage_V"].max()),
        "controller_voltage_error_mean_abs_V": float(np.mean(np.abs(error))),
        "controller_voltage_error_max_abs_V": float(np.max(np.abs(error))),
        "controller_voltage_error_by_current_mV_per_cell": error_by_current(
            error, table["current_A"].to_numpy()
        ),
        "wall_s_per_simulated_s": summary["wall_clock_s"] / duration,
        "cpu_s_per_simulated_s": cpu_s / duration,
        "command": "nrmm " + " ".join(args),
    }


CURRENT_BANDS_A = (-300.0, -100.0, -30.0, -5.0, 5.0, 30.0, 100.0, 300.0)


def error_by_current(error_V: np.ndarray, current_A: np.ndarray) -> dict[str, float]:
    """The controllers' mean voltage error per cell (mV, plant minus model) in bands of the
    pack current: where along the current axis their linear model is off."""
    from nrmm.powertrain.parameters import BatteryParameters

    n_series = BatteryParameters().n_series
    out = {}
    for low, high in itertools.pairwise(CURRENT_BANDS_A):
        inside = (current_A >= low) & (current_A < high)
        if inside.any():
            out[f"{low:g}..{high:g} A"] = float(1e3 * error_V[inside].mean() / n_series)
    return out


def controller_voltage_error_V(table: pd.DataFrame, pack: str) -> np.ndarray:
    """The plant's pack voltage minus what the run's controllers' model says at the same SoC,
    temperature and current (``V_0 + R I``; for ``ecm`` that is the plant's own model)."""
    from nrmm.powertrain.pack import PackState

    model = _controller_model(pack)
    soc, temp = table["soc"].to_numpy(), table["battery_degC"].to_numpy()
    current, voltage = table["current_A"].to_numpy(), table["voltage_V"].to_numpy()
    predicted = np.array(
        [
            model.voltage_V(PackState(float(s), float(t)), float(i))
            for s, t, i in zip(soc, temp, current, strict=True)
        ]
    )
    return voltage - predicted


@functools.cache
def _controller_model(pack: str):
    from dataclasses import replace

    from nrmm.powertrain import ParallelHybridPlant
    from nrmm.powertrain.parameters import PowertrainConfig, load_powertrain_config

    if pack == "ecm-lmn-tables":
        return ParallelHybridPlant(load_powertrain_config(lmn_tables_machine())).pack_model
    config = PowertrainConfig()
    config = replace(config, battery=config.battery.with_pack_model(pack))
    return ParallelHybridPlant(config).pack_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--strategies", nargs="+", default=["hybrid-rule", "hybrid-mpc"])
    args = parser.parse_args()
    rows = []
    for cycle in args.cycles:
        for strategy in args.strategies:
            for pack in PACKS:
                rows.append(run_one(cycle, strategy, pack))
                r = rows[-1]
                print(
                    f"ref-{cycle} {strategy:11s} {pack:14s}: fuel {r['fuel_g']:7.1f} g, SoC end "
                    f"{r['final_soc']:.4f}, outside SoC/I/V {r['time_soc_outside_s']:.2f}/"
                    f"{r['time_current_outside_s']:.2f}/{r['time_voltage_outside_s']:.2f} s, "
                    f"power-limited {r['time_battery_power_limited_s']:.2f} s, max "
                    f"{r['battery_max_degC']:.2f} °C, wall {r['wall_s_per_simulated_s']:.3f} "
                    f"CPU {r['cpu_s_per_simulated_s']:.3f} s per simulated s; |I| max "
                    f"{r['current_abs_max_A']:.0f} A, V {r['voltage_min_V']:.0f}.."
                    f"{r['voltage_max_V']:.0f} V, controller model error mean/max "
                    f"{1e3 * r['controller_voltage_error_mean_abs_V']:.0f}/"
                    f"{1e3 * r['controller_voltage_error_max_abs_V']:.0f} mV",
                    flush=True,
                )
                bands = r["controller_voltage_error_by_current_mV_per_cell"]
                print(
                    "    controllers' error per cell by pack current: "
                    + ", ".join(f"{k} {v:+.0f} mV" for k, v in bands.items()),
                    flush=True,
                )
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "runs.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {OUT / 'runs.json'}")


if __name__ == "__main__":
    main()
