"""Trial: the fuzzy SoC observer on the virtual LFP cell through the Table 3.3 Γ5, ``gamma5-bv``
(Γ5 with the asinh overpotential term) and ``gamma5-lowpass`` (local equivalent circuits), all
from ``python experiments/exp_lmn.py --stage lab`` (ten temperatures, random excitation).

The SoC validation signal at 20, 25 and 30 °C (its first ``--seconds``), from the true start
SoC − 30 %, the observer's process noise Q = 0.01 and 1 (the ``lab`` stage of
``experiments/exp_soc.py`` uses 0.01 at 100 Hz); prints the free-run voltage RMSE of each model
and the RMSE after the first entry into the 2 % band (% SoC, ``entered`` within 300 s), and
how many of each model's local steady-state SoC slopes are negative. A check
of what a better cell model is worth to the estimator, not a tuning: Q is not chosen here. ::

    python tools/lab_observer_trial.py [--seconds 1800]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import numpy as np

from nrmm.battery.estimation.fuzzy import FuzzySocObserver
from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors
from nrmm.battery.models.io import load_model
from nrmm.lab import run_signal

MODELS = {"Γ5": "lab_gamma5.json", "gamma5-bv": "lab_gamma5-bv.json",
          "gamma5-lowpass": "lab_gamma5-lowpass.json"}  # fmt: skip
FOLDER = Path("results/experiments/lmn")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1800.0)
    args = parser.parse_args()
    models = {name: load_model(FOLDER / file) for name, file in MODELS.items()}
    for name, model in models.items():  # the steady-state SoC slopes the observer corrects with
        slopes = np.asarray(FuzzySocObserver(model).design.slopes)
        print(f"{name}: local SoC slopes {slopes.min():.3g} .. {slopes.max():.3g}, "
              f"{int((slopes < 0).sum())} of {slopes.size} negative")  # fmt: skip
    for temp in (20.0, 25.0, 30.0):
        check = run_signal("soc-validation", temp, seed=0, duration_s=args.seconds)
        soc0 = float(check["soc"].iloc[0])
        v = check["voltage_V"].to_numpy(float)
        for name, model in models.items():
            rmse_v = 1e3 * float(np.sqrt(np.mean((model.simulate(check) - v) ** 2)))
            runs = []
            for q in (0.01, 1.0):
                estimator = make_estimator(model, "fuzzy", process_noise=q)
                errors = soc_errors(estimate_records(estimator, [check], soc0 - 0.3))
                after = errors["rmse_after_entry"]
                runs.append(
                    f"Q {q:g}: {'-' if after is None else f'{100 * after:.2f}'} % "
                    f"(entered in time: {errors['entered_in_time']})"
                )
            print(f"{temp:g} °C {name}: voltage RMSE {rmse_v:.1f} mV; " + "; ".join(runs),
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
