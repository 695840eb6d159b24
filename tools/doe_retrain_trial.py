"""Variants of the retrain stage's full-range design, at three temperatures, against random.

``experiments/exp_doe.py --stage retrain`` trains Γ3..Γ5 on a full-range optimal excitation at
ten temperatures; the optimal-trained models lose to an equal budget of the lab's random
excitation. This trial changes the design (shorter rests, longer pieces)
and compares, at 15 / 25 / 35 °C only, each variant's Γ5 and ``gamma5-lowpass`` with the same
structures trained on random excitation of the same length. The check is a SoC validation
signal at 22.5 °C with seed 1, which no reported table uses (the reported ones are at 20, 25 and
30 °C, seed 0).

Run: ``python tools/doe_retrain_trial.py [VARIANT ...]`` (lab runs cached by the lab, designs
under ``results/experiments/doe/trial/``; about 8 min of CPU per variant).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import pandas as pd
from exp_doe import OUT, RETRAIN_DESIGN_KW, RETRAIN_SOC, TEMP

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.structures import GAMMA5, GAMMA5_LOWPASS
from nrmm.signals import error_metrics

TAU_FILE = Path("results/experiments/lmn/lab_tau.json")  # exp_lmn.py --stage lab (run first)
TEMPS = (15.0, 25.0, 35.0)
SEEDS = {15.0: 101, 25.0: 105, 35.0: 109}  # exp_doe's seeds at these temperatures (100 + index)
VARIANTS = {
    "retrain design": {},
    "rests 1x": {"rest_ratio": 1.0},
    "rests 1x, 10 s pieces": {"rest_ratio": 1.0, "max_piece_s": 10.0},
}
# Not measurable: 240 s sequences (a level's histogram bounds then sum to a net charge, which the
# charge-neutral projection refuses).
MODELS = {"gamma5": GAMMA5, "gamma5-lowpass": GAMMA5_LOWPASS}


def _design(name: str) -> pd.DataFrame:
    from nrmm.battery.doe.constraints import design_excitation
    from nrmm.battery.models.io import load_model
    from nrmm.lab import load_cycle
    from nrmm.lab.excitation import limitation_ratio

    path = OUT / "trial" / f"{name.replace(' ', '_').replace(',', '')}.parquet"
    if not path.exists():
        ref = load_model(OUT / "reference.json")
        cycle = load_cycle(ref.capacity_Ah_, ref.dt_s_)
        kw = {**RETRAIN_DESIGN_KW, **VARIANTS[name]}
        design = design_excitation(
            ref, cycle.current_A, RETRAIN_SOC, limitation_ratio, temperature_degC=TEMP, seed=0,
            **kw,
        )  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        design.to_frame().to_parquet(path)
    return pd.read_parquet(path)


def _runs(name: str) -> tuple[list, list]:
    from nrmm.lab import Signal, run_signal

    design = _design(name)
    signal = Signal(
        f"optimal-doe-trial-{name}",
        0.01,
        design["current_A"].to_numpy(float),
        RETRAIN_SOC[1],
        params={"design": {**RETRAIN_DESIGN_KW, **VARIANTS[name]}},
    )
    duration_s = len(design) * 0.01
    optimal = [run_signal("file", t, seed=SEEDS[t], signal=signal) for t in TEMPS]
    random = [run_signal("random", t, seed=SEEDS[t], duration_s=duration_s) for t in TEMPS]
    return optimal, random


def main() -> None:
    from nrmm.lab import run_signal

    tau_s = json.loads(TAU_FILE.read_text())["time_constant_s"]
    check = run_signal("soc-validation", 22.5, seed=1)
    measured = check["voltage_V"].to_numpy(float)
    for name in sys.argv[1:] or list(VARIANTS):
        optimal, random = _runs(name)
        hours = len(optimal[0]) * 0.01 / 3600.0
        for model_name, structure in MODELS.items():
            row = []
            for label, train in (("optimal", optimal), ("random", random)):
                t0 = time.process_time()
                model = LmnCellModel(structure, dt_s=0.01, relaxation_time_constant_s=tau_s)
                model.fit(train)
                w = model.warmup_samples
                nrmse = 100.0 * error_metrics(measured[w:], model.simulate(check)[w:])["nrmse"]
                row.append(f"{label} {nrmse:.2f} % ({time.process_time() - t0:.0f} s)")
            print(f"{name} ({hours:.2f} h per temperature), {model_name}: " + ", ".join(row),
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
