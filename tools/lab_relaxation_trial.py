"""Trial: slow dynamics for ``gamma5-bv`` on the virtual LFP cell, chosen on training data only.

Why: on the Table 3.3 validation signals (``experiments/exp_lmn.py --stage lab``) the error of
``gamma5-bv`` was mostly slow (on the 25 °C SoC validation signal most of its RMS error in the
30 s moving mean, a bias that grew as the SoC walked). Two causes: the models counted the SoC at
eq. 4.19's η = 0.99 while the virtual cell has none of the side reactions behind it (its
capacity check measures η = 1, which the models now take from the tables), and one relaxation
input of τ = 11.2 s with five voltage lags at 100 Hz leaves the slow polarisation barely
determined (the dissertation's remark on Fig. 3.10: a changing relaxation time constant the
fixed filter does not hold). ``--diagnose`` shows both on the Table 3.3 models: the counted
SoC's drift at 0.99 against the lab's reference, and the model's slow and fast error per SoC.

Candidates: ``gamma5-bv`` itself; with first-order low passes of the current (the inputs of the
Panasonic preset) beside its relaxation input, with the output feedback kept; and feedback-free
forms (current, low passes, the asinh term; every local model a local equivalent circuit). Each
is fitted on eight of the ten training temperatures of ``exp_lmn.py`` with the capacity check's
η and checked on the two held out (17.5 and 30 °C), free-run NRMSE %. ``--validate NAME`` fits
one candidate on all ten and gives its Table 3.3 figures. ::

    python tools/lab_relaxation_trial.py [--only NAME,...] [--validate NAME | --diagnose]
"""

from __future__ import annotations

import argparse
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
from nrmm.battery.models.features import (
    OVERPOTENTIAL_COLUMN,
    RELAX_COLUMN,
    SOC_COLUMN,
    lowpass_column,
)
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import GAMMA5_BV, GAMMA5_LOWPASS
from nrmm.lab import run_signal
from nrmm.lab.runs import cached_capacity_check

HELD_OUT = (17.5, 30.0)
TAU_FILE = Path("results/experiments/lmn/lab_tau.json")  # exp_lmn.py --stage lab (run first)


def _lowpasses(taus: tuple[float, ...]) -> tuple[InputTerm, ...]:
    return tuple(InputTerm(lowpass_column(t), 0) for t in taus)


def _with_lowpasses(name: str, taus: tuple[float, ...]):
    return GAMMA5_BV.with_changes(
        name=name, inputs=(*GAMMA5_BV.inputs, *_lowpasses(taus)), lowpass_time_constants_s=taus
    )


def _feedback_free(
    name: str, taus: tuple[float, ...], asinh: bool = True, relax: bool = False, i0: float = 2.5
):
    inputs = (InputTerm(SOC_COLUMN, 0), InputTerm("current_A", 0), *_lowpasses(taus),
              *((InputTerm(OVERPOTENTIAL_COLUMN, 0),) if asinh else ()),
              *((InputTerm(RELAX_COLUMN, 2),) if relax else ()))  # fmt: skip
    return GAMMA5_BV.with_changes(
        name=name, inputs=inputs, output_order=0, lowpass_time_constants_s=taus,
        overpotential_scale_A=i0 if asinh else None,
    )  # fmt: skip


_LOWPASSES_AND_FEEDBACK = {"bv+lp100": (100.0,), "bv+lp30-300": (30.0, 300.0),
                           "bv+lp100-1000": (100.0, 1000.0)}  # fmt: skip
_FEEDBACK_FREE = {  # name: (low passes, the asinh term, the relaxation input[, I0 in A])
    "bv-nofb-lp0.3-3-30-300": ((0.3, 3.0, 30.0, 300.0), True, False),
    "bv-nofb-lp1-10-100-1000": ((1.0, 10.0, 100.0, 1000.0), True, False),
    "nofb-lp0.3-3-30-300": ((0.3, 3.0, 30.0, 300.0), False, False),
    "bv-nofb-lp0.1-1-10-100-1000": ((0.1, 1.0, 10.0, 100.0, 1000.0), True, False),
    "bv-nofb-lp0.3-3-30-300+relax": ((0.3, 3.0, 30.0, 300.0), True, True),
    "bv-nofb-lp3-30-300": ((3.0, 30.0, 300.0), True, False),
    "bv-nofb-lp0.3-3-30-300-I0-1": ((0.3, 3.0, 30.0, 300.0), True, False, 1.0),
    "bv-nofb-lp0.3-3-30-300-I0-5": ((0.3, 3.0, 30.0, 300.0), True, False, 5.0),
}
CANDIDATES = {
    "gamma5-bv": GAMMA5_BV,
    "gamma5-lowpass": GAMMA5_LOWPASS,
    # the same with the sign hysteresis state, and with other charge spans (% of the capacity)
    "gamma5-lowpass-sign": GAMMA5_LOWPASS.with_changes(hysteresis_soc_span=None),
    **{
        f"gamma5-lowpass-span-{100 * f:g}": GAMMA5_LOWPASS.with_changes(hysteresis_soc_span=f)
        for f in (0.0032, 0.0129, 0.0258, 0.0516)
    },
    **{name: _with_lowpasses(name, taus) for name, taus in _LOWPASSES_AND_FEEDBACK.items()},
    **{name: _feedback_free(name, *spec) for name, spec in _FEEDBACK_FREE.items()},
}


def _tau_s() -> float:
    return float(json.loads(TAU_FILE.read_text())["time_constant_s"])


def _fit(name: str, temps: tuple[float, ...]) -> LmnCellModel:
    # the coulombic efficiency the lab's capacity check measured (1: PyBaMM's cell has no side
    # reactions), not eq. 4.19's 0.99, which drifts the counted SoC by 9-11 % over a validation
    eta = float(np.mean(cached_capacity_check().charge_efficiency))
    model = LmnCellModel(CANDIDATES[name], dt_s=0.01, relaxation_time_constant_s=_tau_s(),
                         coulombic_efficiency=min(eta, 1.0))  # fmt: skip
    return model.fit(lab_training_runs(temps))


def _trial(name: str) -> tuple[str, dict[float, float]]:
    model = _fit(name, tuple(t for t in LAB_TEMPS if t not in HELD_OUT))
    checks = {
        t: 100 * errors(model, [r])["nrmse"]
        for t, r in zip(HELD_OUT, lab_training_runs(HELD_OUT), strict=True)
    }
    return name, checks


def _validate(name: str) -> None:
    model = _fit(name, LAB_TEMPS)
    checks = {"temperature validation": run_signal("temperature-validation", 25.0, seed=0)}
    for t in (25.0, 20.0, 30.0):
        checks[f"SoC validation {t:g} °C"] = run_signal("soc-validation", t, seed=0)
    for label, check in checks.items():
        print(f"{name}: {label} {100 * errors(model, [check])['nrmse']:.3f} %", flush=True)


def _diagnose(name: str = "gamma5-bv") -> None:
    """The Table 3.3 model's free-run error: slow (30 s mean) and fast parts, mean per SoC."""
    from nrmm.battery.models.features import coulomb_count
    from nrmm.battery.models.io import load_model

    model = load_model(f"results/experiments/lmn/lab_{name}.json")
    rms = lambda x: 1e3 * float(np.sqrt(np.mean(x**2)))  # noqa: E731
    for signal in ("soc-validation", "temperature-validation"):
        check = run_signal(signal, 25.0, seed=0)
        soc_ref = check["soc"].to_numpy(float)
        counted = coulomb_count(check["current_A"].to_numpy(float), 0.01, model.capacity_Ah_,
                                soc_ref[0], 0.99)  # fmt: skip
        drift, eta = 100 * (counted - soc_ref)[-1], check.attrs["coulombic_efficiency"]
        print(f"{signal} 25 °C: the SoC counted at η = 0.99 ends {drift:+.1f} %-points off "
              f"the reference (η measured: {eta:.6f})")  # fmt: skip
        warm = model.warmup_samples
        err = (model.simulate(check) - check["voltage_V"].to_numpy(float))[warm:]
        soc = check["soc"].to_numpy(float)[warm:]
        slow = np.convolve(err, np.ones(3000) / 3000, mode="same")
        print(f"{name} on {signal} 25 °C: RMSE {rms(err):.1f} mV, slow {rms(slow):.1f}, "
              f"fast {rms(err - slow):.1f} mV, mean {1e3 * err.mean():+.1f} mV")  # fmt: skip
        for lo in np.arange(0.1, 0.9, 0.1):
            mask = (soc >= lo) & (soc < lo + 0.1)
            if mask.sum() > 1000:
                share, mean = 100 * mask.mean(), 1e3 * err[mask].mean()
                print(f"  SoC {lo:.1f}..{lo + 0.1:.1f}: {share:.0f} % of the samples, "
                      f"mean {mean:+.1f} mV, RMS {rms(err[mask]):.1f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(CANDIDATES), help="comma list of candidates")
    parser.add_argument("--validate", choices=sorted(CANDIDATES), default=None)
    parser.add_argument("--diagnose", action="store_true", help="the diagnosis (docstring)")
    args = parser.parse_args()
    if args.diagnose:
        _diagnose()
    elif args.validate:
        _validate(args.validate)
    else:
        with ProcessPoolExecutor(2) as pool:
            for name, checks in pool.map(_trial, args.only.split(",")):
                line = ", ".join(f"{t:g} °C {e:.3f} %" for t, e in checks.items())
                print(f"{name}: held-out {line}, mean {np.mean(list(checks.values())):.3f} %",
                      flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
