"""Trial: the fuzzy observer on an LMN with knee terms, on a fold of the LMN selection.

Fits, on the fold's training data (``experiments/_lmn_panasonic_selection.py``), the LMN with
the SoC in Q (``panasonic18650pf-soc``, "preset" below), it with knee terms (s₀ 0.1; κ, κ·i,
κ·i_30s; ``--ridge`` its local ridge) and ``ecm2rc`` (drive cycles only), and runs the fuzzy
observer on each LMN (the settings chosen by ``exp_soc.py --stage pan-tuning``, R from each
model's own voltage error on its training drive cycles) and the EKF on ``ecm2rc``, from SoC 50
%, on the fold's held-out drive cycle at every temperature. Prints the voltage NRMSE and the
RMSE after the first entry into the 2 % band (% SoC) per file: training data only, never a
validation file. ::

    python tools/soc_knee_trial.py --fold 2 [--ridge 3e-5]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from _lmn_panasonic import REST_KEEP_S, _pan_info
from _lmn_panasonic_data import errors, file_records, make_ecm, make_lmn, weighted_training
from _lmn_panasonic_selection import FOLDS, with_knee
from _soc_panasonic import WRONG_INIT, ekf, fuzzy, run, voltage_sigma_V

from nrmm.battery.models.cell import trim_training_rests
from nrmm.battery.models.features import lowpass_column
from nrmm.battery.models.structures import PANASONIC_18650PF_SOC

TUNING = Path("results/experiments/soc/pan-tuning.json")  # run from the repository root


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fold", type=int, choices=(1, 2), required=True)
    parser.add_argument("--ridge", type=float, default=1e-6)
    args = parser.parse_args()
    if not TUNING.exists():
        raise SystemExit(f"{TUNING}: missing; run python experiments/exp_soc.py --stage pan-tuning")
    chosen = json.loads(TUNING.read_text())["chosen"]
    info = _pan_info(False)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    fold = FOLDS[args.fold - 1]
    train, weights = weighted_training(fold.train_cycles, fold.train_parity, 1.0, cap)
    knee = with_knee(PANASONIC_18650PF_SOC, ("current_A", lowpass_column(30.0)), 0.1)
    lmns = {
        "preset": make_lmn(PANASONIC_18650PF_SOC, cap, tau).fit(train, record_weights=weights),
        "knee": make_lmn(knee, cap, tau, regularization=args.ridge).fit(
            train, record_weights=weights
        ),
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
        for name, estimator in estimators.items():
            nrmse = 100 * errors(voltage_models[name], records)["nrmse"]
            soc = run(estimator, records, WRONG_INIT)[0]
            print(
                f"  {temp} {name:>14}: voltage NRMSE {nrmse:.2f} %, SoC RMSE after entry "
                f"{100 * soc['rmse_after_entry']:.2f} % (entry {soc['first_entry_time_s']:.0f} s)"
            )


if __name__ == "__main__":
    main()
