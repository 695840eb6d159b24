"""Trial: the fuzzy observer on the Panasonic preset (the C/20 OCV curve in Q) against the same
network with the SoC in Q (``panasonic18650pf-soc``, the observer's model of
``experiments/exp_soc.py``), on a fold of the LMN selection.

Fits both LMNs and ``ecm2rc`` (drive cycles only) on the fold's training data
(``experiments/_lmn_panasonic_selection.py``), runs the fuzzy observer on each LMN with the
settings ``exp_soc.py --stage pan-tuning`` chose for the SoC form (its cached result, or else
the choice its results page records: q 3e-12, p 0, h 2, r 1, 10 start-up updates; R from each
model's own voltage error on its training drive cycles) and the EKF on ``ecm2rc``, from SoC 50
% and with a +1 % current offset, on the fold's held-out drive cycle at every temperature.
Prints the voltage NRMSE, the time of the first entry into the 2 % band and the RMSE after it
(% SoC) per file: training data only, never a validation file. ::

    python tools/soc_model_trial.py --fold 1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from _lmn_panasonic import REST_KEEP_S, _pan_info
from _lmn_panasonic_data import errors, file_records, make_ecm, make_lmn, weighted_training
from _lmn_panasonic_selection import FOLDS
from _soc_panasonic import WRONG_INIT, ekf, faulty, fuzzy, run, voltage_sigma_V

from nrmm.battery.models.cell import trim_training_rests
from nrmm.battery.models.structures import PANASONIC_18650PF, PANASONIC_18650PF_SOC

TUNING = Path("results/experiments/soc/pan-tuning.json")  # run from the repository root
RECORDED = {"q": 3e-12, "p": 0.0, "h": 2.0, "r_scale": 1.0, "iterations": 10, "ekf_q_soc": 1e-10}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fold", type=int, choices=(1, 2), required=True)
    args = parser.parse_args()
    chosen = json.loads(TUNING.read_text())["chosen"] if TUNING.exists() else RECORDED
    print(f"observer settings: {chosen}")
    info = _pan_info(False)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    fold = FOLDS[args.fold - 1]
    train, weights = weighted_training(fold.train_cycles, fold.train_parity, 1.0, cap)
    lmns = {
        name: make_lmn(structure, cap, tau).fit(train, record_weights=weights)
        for name, structure in (("SoC in Q", PANASONIC_18650PF_SOC), ("preset", PANASONIC_18650PF))
    }
    drive, _ = weighted_training(fold.train_cycles, fold.train_parity, 0.0, cap)
    ecm = make_ecm(cap).fit(trim_training_rests(drive, REST_KEEP_S))
    estimators = {
        name: fuzzy(model, voltage_sigma_V(model, drive), chosen) for name, model in lmns.items()
    }
    estimators["ekf on ecm2rc"] = ekf(ecm, chosen["ekf_q_soc"])
    voltage_models = {**lmns, "ekf on ecm2rc": ecm}
    print(f"{fold.name}, held-out {fold.check_cycle}, from SoC {WRONG_INIT:.0%}:")
    for temp in ("25degC", "10degC", "0degC"):
        records = list(file_records(temp, fold.check_cycle, cap))
        offset = faulty(records, "offset +1 %", seed=0)
        for name, estimator in estimators.items():
            nrmse = 100 * errors(voltage_models[name], records)["nrmse"]
            soc = run(estimator, records, WRONG_INIT)[0]
            biased = run(estimator, offset, WRONG_INIT)[0]
            print(
                f"  {temp} {name:>14}: voltage NRMSE {nrmse:.2f} %, SoC RMSE after entry "
                f"{100 * soc['rmse_after_entry']:.2f} % (entry {soc['first_entry_time_s']:.0f} s); "
                f"+1 % current offset {100 * biased['rmse_after_entry']:.2f} % "
                f"(entry {biased['first_entry_time_s']:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
