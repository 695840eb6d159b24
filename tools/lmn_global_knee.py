"""Trial: the Panasonic structure with the SoC in Q (``panasonic18650pf-soc``) and *global*
knee terms, on the two folds of the LMN selection.

The knee candidates of ``experiments/exp_lmn.py`` put ``κ, κ·i, κ·i_30s`` into every local
model, where narrow local models at low SoC make them nearly collinear with the affine SoC and
current terms. Here they are global (one coefficient each, shared by all local models), fitted
by backfitting: LOLIMOT on the voltage less the knee part, then the knee coefficients by least
squares on what the network leaves, ``--rounds`` times, starting from a zero knee part. The
model is ``v = LMN(x) + g(x)ᵀβ``. Prints each fold's held-out NRMSE per check set and the mean
(the preset's, from the same folds: 1.11 / 1.50 %). Not a candidate of the selection, because
the model files and the observer have no global terms. ::

    python tools/lmn_global_knee.py --fold 1 [--rounds 2] [--knee-soc 0.1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from _lmn_panasonic import _pan_info
from _lmn_panasonic_data import make_lmn, weighted_training
from _lmn_panasonic_selection import FOLDS, check_sets

from nrmm.battery.models.features import knee_factor, lowpass_column
from nrmm.battery.models.structures import PANASONIC_18650PF_SOC
from nrmm.signals import error_metrics


def knee_regressors(model, table, knee_soc: float) -> np.ndarray:
    """``[κ(k), κ(k-1) i(k-1), κ(k-1) i_30s(k-1)]`` of a table (the model's counted SoC and
    features; the products delayed as the structure's current), (N, 3)."""
    features = model.features(table)
    k = knee_factor(features["soc_counted"].to_numpy(float), knee_soc)
    i = table["current_A"].to_numpy(float)
    i30 = features[lowpass_column(30.0)].to_numpy(float)

    def delayed(x: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], x[:-1]])

    return np.column_stack([k, delayed(k * i), delayed(k * i30)])


def fit(fold, cap: float, tau: float, rounds: int, knee_soc: float):
    train, weights = weighted_training(fold.train_cycles, fold.train_parity, 1.0, cap)
    beta = np.zeros(3)
    model = None
    for r in range(rounds):
        shifted = []
        for table in train:
            t = table.copy()
            t.attrs = dict(table.attrs)
            if model is not None:
                t["voltage_V"] = t["voltage_V"] - knee_regressors(model, table, knee_soc) @ beta
            shifted.append(t)
        model = make_lmn(PANASONIC_18650PF_SOC, cap, tau).fit(shifted, record_weights=weights)
        g = np.vstack([knee_regressors(model, t, knee_soc)[model.warmup_samples :] for t in train])
        rest = np.concatenate(
            [
                (t["voltage_V"].to_numpy(float) - model.simulate(t))[model.warmup_samples :]
                for t in train
            ]
        )
        w = np.concatenate(
            [
                np.full(len(t) - model.warmup_samples, wt)
                for t, wt in zip(train, weights, strict=True)
            ]
        )
        beta = np.linalg.lstsq(g * np.sqrt(w)[:, None], rest * np.sqrt(w), rcond=None)[0]
        print(f"  round {r + 1}: β = {np.array2string(beta, precision=4)}", flush=True)
    return model, beta


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fold", type=int, choices=(1, 2), required=True)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--knee-soc", type=float, default=0.1)
    args = parser.parse_args()
    info = _pan_info(False)
    cap, tau = info["c20"]["capacity_Ah"], info["tau_s"]
    fold = FOLDS[args.fold - 1]
    model, beta = fit(fold, cap, tau, args.rounds, args.knee_soc)
    held = {}
    for name, records in check_sets(fold, cap).items():
        warm = model.warmup_samples
        y = np.concatenate([r["voltage_V"].to_numpy(float)[warm:] for r in records])
        y_hat = np.concatenate(
            [
                (model.simulate(r) + knee_regressors(model, r, args.knee_soc) @ beta)[warm:]
                for r in records
            ]
        )
        held[name] = 100 * error_metrics(y, y_hat)["nrmse"]
    for name, value in held.items():
        print(f"{fold.name} {name}: {value:.2f} %")
    print(f"{fold.name} mean: {np.mean(list(held.values())):.2f} %")


if __name__ == "__main__":
    main()
