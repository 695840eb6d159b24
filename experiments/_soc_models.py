"""The Panasonic cell models of the SoC experiment, fitted once and kept as model files.

Five pairs of models (the observer's LMN, :data:`OBSERVER_LMN`, and the ``ecm2rc`` baseline,
fitted as ``experiments/exp_lmn.py`` does: the LMN with the HPPC pulse tests, the ECM on the
drive cycles alone), at 0/10/25 °C: four leave-one-cycle-out pairs (split ``without-Cycle_k``:
fitted on the other three of Cycle_1..4 and the HPPC levels of even index), on which the
observers are *tuned*, each run on the cycle its models have not seen, so that the tuning sees
the voltage error a model makes on data it was not fitted to, as on a validation file; and one
pair on Cycle_1..4 (and every HPPC level, split ``final``), which the validation files
(HWFET/HWFTa, NN) are estimated with. The files live in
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
FINAL_CYCLES = ("Cycle_1", "Cycle_2", "Cycle_3", "Cycle_4")
HELD_OUT_SPLITS = tuple(f"without-{c}" for c in FINAL_CYCLES)  # the tuning's models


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


def split_cycles(split: str) -> tuple[str, ...]:
    """The drive cycles of ``split``: ``final`` (Cycle_1..4) or ``without-Cycle_k`` (the others)."""
    if split == "final":
        return FINAL_CYCLES
    if split in HELD_OUT_SPLITS:
        return tuple(c for c in FINAL_CYCLES if c != split.removeprefix("without-"))
    raise ValueError(f"split: {split!r}; expected 'final' or one of {HELD_OUT_SPLITS}")


def _model_path(kind: str, split: str) -> Path:
    return OUT / f"panasonic_{kind}_{split}.json"


def _is_current(kind: str, split: str) -> bool:
    path = _model_path(kind, split)
    config_path = path.with_suffix(".config.json")
    config = json.loads(json.dumps(_config(kind, split_cycles(split))))  # tuples become lists
    return (
        path.exists()
        and config_path.exists()
        and json.loads(config_path.read_text()).get("config") == config
    )


def _fit_and_save(job: tuple[str, str]) -> None:
    kind, split = job
    cycles = split_cycles(split)
    OUT.mkdir(parents=True, exist_ok=True)
    c0 = time.process_time()
    model = _fit(kind, cycles)
    cpu = time.process_time() - c0
    path = _model_path(kind, split)
    save_model(model, path)
    path.with_suffix(".config.json").write_text(
        json.dumps({"config": _config(kind, cycles), "fit_cpu_s": cpu}, indent=1)
    )
    print(f"fitted {path} in {cpu:.0f} CPU s", flush=True)


def panasonic_model(kind: str, split: str):
    """The ``kind`` (``lmn``/``ecm2rc``) model of ``split`` (see :func:`split_cycles`), fitted
    on first use."""
    if not _is_current(kind, split):
        _fit_and_save((kind, split))
    return load_model(_model_path(kind, split))


def model_paths(workers: int = 2) -> list[Path]:
    """Every Panasonic model file and its configuration, the missing ones fitted first, on
    ``workers`` processes (so that a stage's cache key, which hashes them, is the same before and
    after its first run)."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(kind, split) for split in (*HELD_OUT_SPLITS, "final") for kind in ("lmn", "ecm2rc")]
    missing = [job for job in jobs if not _is_current(*job)]
    if missing:
        with ProcessPoolExecutor(min(workers, len(missing))) as pool:
            list(pool.map(_fit_and_save, missing))
    return sorted(_model_path(kind, split) for kind, split in jobs) + sorted(
        _model_path(kind, split).with_suffix(".config.json") for kind, split in jobs
    )


if __name__ == "__main__":
    model_paths()
