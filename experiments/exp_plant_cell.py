"""Experiment: the shipped plant cell model, an LMN identified on the virtual LFP cell.

Stages (rerun with ``--force``):

* ``lab``: the lab runs (cached by the lab itself under ``$NRMM_CACHE``): the random
  excitation at 15, 20, 25, 30, 35 °C (1500 s each at 0.01 s, seeds 300..304) for training; a
  random excitation at 27.5 °C (600 s, seed 399) and a short SoC validation at 25 °C (the load
  cycle with a 2C offset walking 0.7 -> 0.4 -> 0.6) for the check.
* ``fit``: the ``plant-lfp`` structure (:data:`nrmm.powertrain.lmn_pack.PLANT_CELL_STRUCTURE`:
  no output feedback, undelayed current and its low-passed copies, so the network is valid at
  any sampling interval) fitted by LOLIMOT on the training runs, resampled to 0.1 s; its
  free-run error on the check runs at the plant's 0.01 s (the pack's own streaming step) and
  the model file with its provenance written to ``src/nrmm/data/cells/``.

Training on the random excitation only: on a split of the training runs (fit random 15/25/35 °C,
check random 20/30 °C and a step profile at 25 °C), adding step profiles with rests at 15 and
35 °C (1.8·10⁶ samples each) took the step profile's NRMSE from 5.67 % to 3.76 % but the random
runs' from 2.95/2.66 % to 4.56/4.66 %; the plant sees load cycles, which are the random kind.

The cell without the lab sample's contact resistance (the bench's 2 mΩ of clamps and leads):
in the pack the cells are welded into modules and the connections are the module model's
``connection_resistance_ohm`` (Σ2, eq. 2.27). With the sample's 2 mΩ the 192S2P pack met its
550 V floor at 126 A instead of its 200 A limit (`python tools/pack_capability.py --lab`).

Run: ``NRMM_CACHE=.cache/nrmm-lab python experiments/exp_plant_cell.py [--stage lab|fit|all]``
(``--contact-resistance-ohm R --out FILE``: the same on a virtual cell of another contact
resistance, into another file, for a trial).
The lab runs take about 3 min CPU from an empty cache, the fit about 20 s.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores: threaded BLAS only spins

from pathlib import Path
from typing import Any

TRAIN_TEMPERATURES_DEGC = (15.0, 20.0, 25.0, 30.0, 35.0)
TRAIN_DURATION_S = 1500.0
TRAIN_SEED = 300
CHECK_RANDOM = {"temperature_degC": 27.5, "seed": 399, "duration_s": 600.0}
CHECK_SOC = {
    "temperature_degC": 25.0,
    "seed": 0,
    "signal_kwargs": {"soc_targets": (0.7, 0.4, 0.6), "offset_crate": 2.0},
}


PLANT_CONTACT_RESISTANCE_OHM = 0.0  # the bare cell: the pack's connections are in Σ2


def _cell(contact_resistance_ohm: float | None) -> Any:
    """The virtual cell with the plant cell's contact resistance, or another one."""
    from nrmm.lab.cell import LfpCellConfig

    if contact_resistance_ohm is None:
        contact_resistance_ohm = PLANT_CONTACT_RESISTANCE_OHM
    return LfpCellConfig(contact_resistance_ohm=contact_resistance_ohm)


def training_runs(contact_resistance_ohm: float | None = None) -> list[Any]:
    """The training measurement tables (one per temperature)."""
    from nrmm.lab import run_signal

    config = _cell(contact_resistance_ohm)
    return [
        run_signal(
            "random",
            temperature_degC=t,
            seed=TRAIN_SEED + k,
            duration_s=TRAIN_DURATION_S,
            config=config,
        )
        for k, t in enumerate(TRAIN_TEMPERATURES_DEGC)
    ]


def check_runs(contact_resistance_ohm: float | None = None) -> dict[str, Any]:
    """The check measurement tables, by name."""
    from nrmm.lab import run_signal

    config = _cell(contact_resistance_ohm)
    return {
        "random 27.5 °C": run_signal("random", **CHECK_RANDOM, config=config),
        "SoC validation 25 °C": run_signal("soc-validation", **CHECK_SOC, config=config),
    }


def stage_lab(contact_resistance_ohm: float | None = None) -> None:
    for table in training_runs(contact_resistance_ohm):
        print(f"  train: {len(table)} samples", flush=True)
    for name, table in check_runs(contact_resistance_ohm).items():
        print(f"  check {name}: {len(table)} samples", flush=True)


def stage_fit(
    contact_resistance_ohm: float | None = None, out: str | None = None
) -> dict[str, Any]:
    """Fit, check at the plant's step, write the model file and its provenance sidecar (the
    shipped file unless ``out``)."""
    import json
    import subprocess
    import time

    import numpy as np
    from _results import ROOT

    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.io import save_model
    from nrmm.battery.models.structures import PLANT_LFP
    from nrmm.lab.runs import LAB_VERSION
    from nrmm.powertrain.lmn_pack import pack_controller_tables
    from nrmm.powertrain.parameters import BatteryParameters
    from nrmm.signals import error_metrics

    train = training_runs(contact_resistance_ohm)
    cpu = time.process_time()
    model = LmnCellModel(PLANT_LFP, dt_s=0.01, refine_iterations=0).fit(train)
    fit_cpu_s = time.process_time() - cpu
    cell = _cell(contact_resistance_ohm)
    model.training_["sources"] = [
        f"virtual LFP cell (nrmm.lab v{LAB_VERSION}, contact resistance "
        f"{cell.contact_resistance_ohm * 1e3:g} mΩ), random excitation {t:g} °C, "
        f"{TRAIN_DURATION_S:g} s, seed {TRAIN_SEED + k}"
        for k, t in enumerate(TRAIN_TEMPERATURES_DEGC)
    ]
    checks = {}
    for name, table in check_runs(contact_resistance_ohm).items():
        measured = table["voltage_V"].to_numpy(float)
        checks[name] = {
            k: float(v) for k, v in error_metrics(measured, streamed_voltage(model, table)).items()
        }
        print(f"  {name}: NRMSE {100 * checks[name]['nrmse']:.2f} %", flush=True)
    shipped = ROOT / "src" / "nrmm" / "data" / "cells" / "lfp_virtual_cell_lmn.json"
    target = shipped if out is None else Path(out).resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, target)
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    provenance = {
        "model_file": target.name,
        "what": "LMN of the virtual LFP cell (PyBaMM Prada2013 made into cell B), structure "
        "plantlfp, for the plant pack nrmm.powertrain.lmn_pack.LmnPack",
        "command": "NRMM_CACHE=.cache/nrmm-lab python experiments/exp_plant_cell.py --stage all",
        "code_commit": commit,  # the code it was fitted with (the file's own commit follows)
        "training": model.training_["sources"],
        "n_training_samples": int(sum(len(t) for t in train)),
        "structure": PLANT_LFP.description,
        "n_local_models": int(model.network_.n_local_models),
        "refinement": "none (LOLIMOT only: without output feedback its least squares already "
        "minimise the free-run error)",
        "fit_cpu_s": round(fit_cpu_s, 1),
        "check_free_run_at_0.01_s": checks,
        "capacity_Ah": model.capacity_Ah_,
        "soc_range": list(model.network_.scalers["soc_counted"]),
        "temperature_range_degC": list(model.network_.scalers["temperature_degC"]),
        "controller_tables": pack_controller_tables(model, BatteryParameters(), 0.0).source,
        "v0_against_true_ocv_25degC_soc_0.2_0.8_mV": v0_against_true_ocv(model),
    }
    sidecar = target.with_suffix(".provenance.json")
    sidecar.write_text(json.dumps(provenance, indent=2, ensure_ascii=False) + "\n")
    print(f"  wrote {target} and {sidecar.name} (fit {fit_cpu_s:.0f} s CPU)")
    return {"checks": checks, "mean_nrmse": float(np.mean([c["nrmse"] for c in checks.values()]))}


def v0_against_true_ocv(model: Any) -> dict[str, float]:
    """The model's V0 and the controllers' OCV table against the virtual cell's true OCV (the
    mean of both hysteresis branches) at 25 °C, SoC 0.2..0.8: mean and largest |error| in mV."""
    import numpy as np

    from nrmm.battery.models.interpret import lookup_tables
    from nrmm.lab import true_ocv
    from nrmm.powertrain.lmn_pack import pack_controller_tables
    from nrmm.powertrain.parameters import BatteryParameters

    soc = np.arange(0.2, 0.801, 0.05)
    true = true_ocv(soc, model.capacity_Ah_)
    v0 = np.asarray(lookup_tables(model, soc, (25.0,))["v0_V"])[:, 0]
    tables = pack_controller_tables(model, BatteryParameters(), 0.0)
    table = np.interp(soc, tables.soc, tables.ocv_V)
    return {
        "model_v0_mean": float(1e3 * np.mean(np.abs(v0 - true))),
        "model_v0_max": float(1e3 * np.max(np.abs(v0 - true))),
        "controller_table_mean": float(1e3 * np.mean(np.abs(table - true))),
        "controller_table_max": float(1e3 * np.max(np.abs(table - true))),
    }


def streamed_voltage(model: Any, table: Any) -> Any:
    """The cell voltage of ``table``'s current stepped through the plant's streaming cell at the
    table's own step (the cell's measured temperature as its input), as the pack steps it."""
    import numpy as np

    from nrmm.powertrain.lmn_cell_step import StreamingCell

    cell_step = StreamingCell(model)
    current = table["current_A"].to_numpy(float)
    temperature = table["temperature_degC"].to_numpy(float)
    dt_s = float(table["time_s"].iloc[1] - table["time_s"].iloc[0])
    cell = cell_step.at_rest(float(table["soc"].iloc[0]), temperature[0])
    out = np.empty(current.size)
    for k in range(current.size):
        cell = cell._replace(temperature_degC=float(temperature[k]))
        cell, out[k] = cell_step.advance(cell, float(current[k]), dt_s, model.capacity_Ah_, 1.0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", choices=("lab", "fit", "all"), default="all")
    parser.add_argument("--force", action="store_true")
    parser.add_argument(
        "--contact-resistance-ohm",
        type=float,
        default=None,
        help="the virtual cell's contact resistance (default 0: the bare cell); a trial",
    )
    parser.add_argument("--out", default=None, help="model file (default: the shipped one)")
    args = parser.parse_args()
    if args.stage in ("lab", "all"):
        stage_lab(args.contact_resistance_ohm)
    if args.stage in ("fit", "all"):
        stage_fit(args.contact_resistance_ohm, args.out)


if __name__ == "__main__":
    main()
