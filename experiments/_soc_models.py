"""The Panasonic cell models of the SoC experiment, fitted once and kept as model files.

Two pairs of models (the observer's LMN, :data:`OBSERVER_LMN`, and the ``ecm2rc`` baseline,
fitted as ``experiments/exp_lmn.py`` does: the LMN with the HPPC pulse tests, the ECM on the
drive cycles alone): one on Cycle_1..3 of 0/10/25 °C (and the HPPC levels of even index), on
which the observers are *tuned* with Cycle_4 as the check; one on Cycle_1..4 (and every HPPC level),
which the validation files (HWFET/HWFTa, NN) are estimated with. The files live in
``results/experiments/soc/``; a file is reused while the configuration written next to it
(``<name>.config.json``) is unchanged (not keyed on the library's code: the estimators change
far more often than the cell models, and a model file is validated on load). Delete the files
to refit.

Run alone: ``python experiments/_soc_models.py`` (a few CPU minutes per LMN).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.io import load_model, save_model
from nrmm.battery.models.structures import PANASONIC_18650PF
from nrmm.signals import read_measurement

OUT = Path("results/experiments/soc")
PANASONIC = Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
PAN_DT = 0.1
PAN_TEMPS = ("25degC", "10degC", "0degC")
CAPACITY_AH = 2.794  # the C/20 capacity exp_lmn.py measures at 25 °C
# The observer's cell model: the Panasonic preset (the C/20 OCV curve in Q in place of the SoC,
# and the knee products), the LMN experiment's choice. Its local gains are designed on the
# curve's slope at each local model's SoC centre and its output row follows the curve, so the
# knee that made the SoC form with knee terms fail its tuning (docs/soc-estimation.md) is seen.
# On both training folds it beat the SoC form (panasonic18650pf-soc) at the SoC form's tuned
# settings (`python tools/soc_model_trial.py --fold 1|2`).
OBSERVER_LMN = PANASONIC_18650PF
TUNING_CYCLES = ("Cycle_1", "Cycle_2", "Cycle_3")
CHECK_CYCLE = "Cycle_4"
FINAL_CYCLES = ("Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4")


def pan_file(temp: str, name: str) -> Path:
    hits = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    if len(hits) != 1:
        raise FileNotFoundError(f"Panasonic file {temp} {name}: found {hits}")
    return hits[0]


def pan_records(temp: str, name: str) -> list:
    table = read_measurement(pan_file(temp, name), capacity_Ah=CAPACITY_AH)
    return prepare_records(table, PAN_DT, max_gap_s=120.0)


def pan_load(names: tuple[str, ...]) -> list:
    return [r for t in PAN_TEMPS for n in names for r in pan_records(t, n)]


def _pulse_levels(kind: str, cycles: tuple[str, ...]) -> str | None:
    """The HPPC levels in the LMN's training data (as exp_lmn.py): even ones with the tuning
    cycles, all with the final ones; none for the ECM."""
    if kind != "lmn":
        return None
    return "all" if cycles == FINAL_CYCLES else "even"


def _config(kind: str, cycles: tuple[str, ...]) -> dict[str, Any]:
    structure = OBSERVER_LMN.to_dict() if kind == "lmn" else None
    return {"kind": kind, "cycles": list(cycles), "temperatures": list(PAN_TEMPS),
            "capacity_Ah": CAPACITY_AH, "dt_s": PAN_DT, "structure": structure,
            "pulse_tests": _pulse_levels(kind, cycles)}  # fmt: skip


def _fit(kind: str, cycles: tuple[str, ...]):
    if kind == "lmn":
        from _lmn_panasonic import training_records

        levels = {"all": None, "even": 0}[_pulse_levels(kind, cycles) or "all"]
        train = training_records(cycles, levels, CAPACITY_AH)
        return LmnCellModel(OBSERVER_LMN, dt_s=PAN_DT, capacity_Ah=CAPACITY_AH).fit(train)
    train = pan_load(cycles)
    return Ecm2RcModel(
        dt_s=PAN_DT, capacity_Ah=CAPACITY_AH, current_delay=1, temperature_nodes=(0.0, 10.0, 25.0)
    ).fit(train)


def panasonic_model(kind: str, split: str):
    """The ``kind`` (``lmn``/``ecm2rc``) model of ``split`` (``tuning``: Cycle_1..3,
    ``final``: Cycle_1..4), fitted on first use."""
    cycles = {"tuning": TUNING_CYCLES, "final": FINAL_CYCLES}[split]
    path = OUT / f"panasonic_{kind}_{split}.json"
    config_path = path.with_suffix(".config.json")
    config = json.loads(json.dumps(_config(kind, cycles)))  # as stored: tuples become lists
    if path.exists() and config_path.exists():
        if json.loads(config_path.read_text()).get("config") == config:
            return load_model(path)
    OUT.mkdir(parents=True, exist_ok=True)
    c0 = time.process_time()
    model = _fit(kind, cycles)
    cpu = time.process_time() - c0
    save_model(model, path)
    config_path.write_text(json.dumps({"config": config, "fit_cpu_s": cpu}, indent=1))
    print(f"fitted {path} in {cpu:.0f} CPU s", flush=True)
    return model


def model_paths() -> list[Path]:
    """Every Panasonic model file and its configuration, each fitted first if missing (so that
    a stage's cache key, which hashes them, is the same before and after its first run)."""
    for split in ("tuning", "final"):
        for kind in ("ecm2rc", "lmn"):
            panasonic_model(kind, split)
    return sorted(OUT.glob("panasonic_*_*.json"))


if __name__ == "__main__":
    model_paths()
