"""Trial: a feedback-free LMN with the virtual LFP cell's OCV curve in Q (the Panasonic
preset's treatment) against the plant cell structure ``plantlfp`` (the SoC in Q), as models
for the fuzzy SoC observer on the virtual cell.

The curve is the virtual cell's own true OCV (the mean of both hysteresis branches,
:func:`nrmm.lab.true_ocv`, at SoC 0, 0.01, …, 1): an upper bound of what a slow OCV test in
the lab would give, not a measurement. Both structures: ``plantlfp``'s partitions and low
passes, M = 20; fitted on exp_lmn's ten random-excitation runs. Printed per SoC validation
signal (20, 25, 30 °C, first ``--seconds``): the free-run voltage RMSE, the number of negative
local SoC slopes, and the observer's RMSE after entry from SoC − 30 % at Q = 0.01. ::

    python tools/lab_curve_trial.py [--seconds 1800]
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import numpy as np
from _lmn_lab import lab_training_runs

from nrmm.battery.estimation.fuzzy import FuzzySocObserver
from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import OCV_COLUMN, SOC_COLUMN
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import PLANT_LFP
from nrmm.lab import run_signal, true_ocv


def _structures(capacity_Ah: float) -> dict:
    soc = np.linspace(0.0, 1.0, 101)
    curve = (tuple(soc), tuple(float(v) for v in true_ocv(soc, capacity_Ah)))
    inputs = tuple(InputTerm(OCV_COLUMN, 0) if t.column == SOC_COLUMN else t
                   for t in PLANT_LFP.inputs)  # fmt: skip
    return {
        "plantlfp (SoC in Q)": PLANT_LFP,
        "plantlfp, OCV curve in Q": PLANT_LFP.with_changes(
            name="plantlfp-curve", inputs=inputs, ocv_curve=curve
        ),
    }


def _fit(job):
    name, structure = job
    train = lab_training_runs()
    return name, LmnCellModel(structure, dt_s=0.01).fit(train)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1800.0)
    args = parser.parse_args()
    capacity = float(lab_training_runs((25.0,))[0].attrs["capacity_Ah"])
    with ProcessPoolExecutor(2) as pool:
        models = dict(pool.map(_fit, _structures(capacity).items()))
    for name, model in models.items():
        slopes = np.asarray(FuzzySocObserver(model).design.slopes)
        print(f"{name}: {int((slopes < 0).sum())} of {slopes.size} local SoC slopes negative")
    for temp in (20.0, 25.0, 30.0):
        check = run_signal("soc-validation", temp, seed=0, duration_s=args.seconds)
        soc0, v = float(check["soc"].iloc[0]), check["voltage_V"].to_numpy(float)
        for name, model in models.items():
            rmse_v = 1e3 * float(np.sqrt(np.mean((model.simulate(check) - v) ** 2)))
            est = make_estimator(model, "fuzzy", process_noise=0.01)
            err = soc_errors(estimate_records(est, [check], soc0 - 0.3))
            after = err["rmse_after_entry"]
            print(f"{temp:g} °C {name}: voltage RMSE {rmse_v:.1f} mV, RMSE after entry "
                  f"{'-' if after is None else f'{100 * after:.2f}'} % (entered in time: "
                  f"{err['entered_in_time']})", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
