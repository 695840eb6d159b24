"""Choose the plant cell's structure on a split of its training runs.

Fits candidates around :data:`nrmm.battery.models.structures.PLANT_LFP` on the training runs of
``experiments/exp_plant_cell.py`` at 15 / 25 / 35 °C and reports the free-run NRMSE on the other
two (20 / 30 °C), LOLIMOT only as the shipped fit. The check runs the experiment reports are not
used. A candidate replaces the shipped structure only if it is lower on both by > 0.05
%-points.

Run: ``python tools/plant_cell_trial.py [NAME ...]`` (after ``exp_plant_cell.py --stage lab``
filled the lab cache; about 15 s of CPU per candidate).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from exp_plant_cell import TRAIN_TEMPERATURES_DEGC, training_runs

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import OVERPOTENTIAL_COLUMN, lowpass_column
from nrmm.battery.models.structures import PLANT_LFP, InputTerm
from nrmm.signals import error_metrics

FIT, CHECK = (15.0, 25.0, 35.0), (20.0, 30.0)
_NO_ASINH = tuple(t for t in PLANT_LFP.inputs if t.column != OVERPOTENTIAL_COLUMN)
CANDIDATES = {
    "plantlfp": PLANT_LFP,
    "without the asinh term": PLANT_LFP.with_changes(
        name="a", inputs=_NO_ASINH, overpotential_scale_A=None
    ),
    "SoC slopes unconstrained": PLANT_LFP.with_changes(name="b", monotone_soc=False),
    "+ 0.3 s low pass": PLANT_LFP.with_changes(
        name="c",
        inputs=(*PLANT_LFP.inputs, InputTerm(lowpass_column(0.3), 0)),
        lowpass_time_constants_s=(0.3, 3.0, 30.0, 300.0),
    ),
    "hysteresis driven by the charge (0.64 %)": PLANT_LFP.with_changes(
        name="d", hysteresis_soc_span=0.0064
    ),
}


def main() -> None:
    runs = dict(zip(TRAIN_TEMPERATURES_DEGC, training_runs(), strict=True))
    fit = [runs[t] for t in FIT]
    for name in sys.argv[1:] or list(CANDIDATES):
        t0 = time.process_time()
        model = LmnCellModel(CANDIDATES[name], dt_s=0.01, refine_iterations=0).fit(fit)
        errors = []
        for t in CHECK:
            measured = runs[t]["voltage_V"].to_numpy(float)[model.warmup_samples :]
            simulated = model.simulate(runs[t])[model.warmup_samples :]
            errors.append(100.0 * error_metrics(measured, simulated)["nrmse"])
        cpu_s = time.process_time() - t0
        shown = " / ".join(f"{e:.2f}" for e in errors)
        print(f"{name:42s} {shown} %  ({cpu_s:.0f} s CPU)", flush=True)


if __name__ == "__main__":
    main()
