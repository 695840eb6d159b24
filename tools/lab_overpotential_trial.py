"""Trial: Γ5 on the virtual LFP cell with an instantaneous Butler-Volmer-shaped current term,
``I0·asinh(I/I0)`` (column ``current_asinh_A``), beside its linear current lags.

Why: on the SoC validation signal the Table 3.3 Γ5 (``experiments/exp_lmn.py --stage lab``)
errs by about -95 mV at the discharge peaks (-80..-100 A) and by +8 mV at -20..-40 A: the
cell's overpotential grows less than linearly with the current, and Γ5's local models are
linear in it within each (SoC, hysteresis, temperature) region.

Training data only for the choice: the lab's random excitation at the ten temperatures of
``exp_lmn.py`` (2000 s each), fitted on eight and checked on the two held out (17.5 and 30 °C),
for I0 of :data:`I0_A`; the NRMSE (% of each file's voltage range, as ``exp_lmn.py``) per held-out
file. With ``--validate`` also the Table 3.3 validation signals for plain Γ5 and the variant of
the I0 given. With ``--by-current`` the diagnosis behind it: the Table 3.3 Γ5's free-run error
(``results/experiments/lmn/lab_gamma5.json``) on the 25 °C SoC validation signal, its slow
(60 s moving mean) and fast parts and its mean per current range. ::

    python tools/lab_overpotential_trial.py [--validate I0 | --by-current]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import numpy as np
from _lmn_lab import LAB_TEMPS, lab_training_runs
from _lmn_panasonic_data import errors

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import GAMMA5
from nrmm.lab import run_signal

I0_A = (5.0, 8.0, 15.0, 40.0)
HELD_OUT = (17.5, 30.0)
COLUMN = "current_asinh_A"
TAU_FILE = Path("results/experiments/lmn/lab_tau.json")  # exp_lmn.py --stage lab (run first)
TAU_S = json.loads(TAU_FILE.read_text())["time_constant_s"] if TAU_FILE.exists() else None


def _with_asinh(table, i0: float | None):
    if i0 is None:
        return table
    out = table.copy()
    out.attrs = dict(table.attrs)
    out[COLUMN] = i0 * np.arcsinh(out["current_A"].to_numpy(float) / i0)
    return out


def _structure(i0: float | None):
    if i0 is None:
        return GAMMA5
    return GAMMA5.with_changes(
        name=f"gamma5-asinh-{i0:g}", inputs=(*GAMMA5.inputs, InputTerm(COLUMN, 0))
    )


def _trial(i0: float | None) -> dict:
    fit_temps = [t for t in LAB_TEMPS if t not in HELD_OUT]
    train = [_with_asinh(r, i0) for r in lab_training_runs(tuple(fit_temps))]
    model = LmnCellModel(_structure(i0), dt_s=0.01, relaxation_time_constant_s=TAU_S).fit(train)
    checks = {
        t: errors(model, [_with_asinh(r, i0)])
        for t, r in zip(HELD_OUT, lab_training_runs(HELD_OUT), strict=True)
    }
    return {"i0": i0, "checks": checks}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--validate", type=float, default=None, metavar="I0")
    parser.add_argument(
        "--i0", default="none," + ",".join(f"{i:g}" for i in I0_A),
        help="comma list of I0 (A) to try; 'none' is Γ5 itself",
    )  # fmt: skip
    parser.add_argument("--by-current", action="store_true", help="the diagnosis (docstring)")
    args = parser.parse_args()
    if args.by_current:
        _by_current()
        return
    if args.validate is None:
        i0s = [None if x.strip() == "none" else float(x) for x in args.i0.split(",")]
        with ProcessPoolExecutor(2) as pool:
            for res in pool.map(_trial, i0s):
                label = "Γ5" if res["i0"] is None else f"Γ5 + I0 asinh(I/I0), I0 = {res['i0']:g} A"
                line = ", ".join(
                    f"{t:g} °C {100 * e['nrmse']:.3f} %" for t, e in res["checks"].items()
                )
                print(f"{label}: held-out {line}", flush=True)
        return
    with ProcessPoolExecutor(2) as pool:
        for i0, line in pool.map(_validate, (None, args.validate)):
            print(f"{'Γ5' if i0 is None else f'I0 {i0:g} A'}: {line}", flush=True)


CURRENT_BINS_A = (-100.0, -80.0, -60.0, -40.0, -20.0, -10.0, 10.0, 20.0, 40.0, 62.0)


def _by_current() -> None:
    from nrmm.battery.models.io import load_model

    model = load_model("results/experiments/lmn/lab_gamma5.json")
    check = run_signal("soc-validation", 25.0, seed=0)
    warm = model.warmup_samples
    err = (model.simulate(check) - check["voltage_V"].to_numpy(float))[warm:]
    current = check["current_A"].to_numpy(float)[warm:]
    slow = np.convolve(err, np.ones(6000) / 6000, mode="same")  # 60 s at 100 Hz
    rms = lambda x: 1e3 * float(np.sqrt(np.mean(x**2)))  # noqa: E731
    print(f"Γ5 on the 25 °C SoC validation: RMSE {rms(err):.1f} mV, slow part {rms(slow):.1f}, "
          f"fast part {rms(err - slow):.1f} mV")  # fmt: skip
    for lo, hi in itertools.pairwise(CURRENT_BINS_A):
        mask = (current >= lo) & (current < hi)
        if mask.any():
            print(f"  I {lo:g}..{hi:g} A: {100 * mask.mean():.1f} % of the samples, mean error "
                  f"{1e3 * err[mask].mean():+.1f} mV, RMS {rms(err[mask]):.1f} mV")  # fmt: skip


def _validate(i0: float | None) -> tuple[float | None, str]:
    """Fitted on all ten training runs, the NRMSE on the Table 3.3 validation signals."""
    train = [_with_asinh(r, i0) for r in lab_training_runs()]
    model = LmnCellModel(_structure(i0), dt_s=0.01, relaxation_time_constant_s=TAU_S).fit(train)
    checks = {"temperature validation": run_signal("temperature-validation", 25.0, seed=0)}
    for t in (25.0, 20.0, 30.0):
        checks[f"SoC validation {t:g} °C"] = run_signal("soc-validation", t, seed=0)
    return i0, ", ".join(
        f"{k} {100 * errors(model, [_with_asinh(c, i0)])['nrmse']:.3f} %" for k, c in checks.items()
    )


if __name__ == "__main__":
    main()
