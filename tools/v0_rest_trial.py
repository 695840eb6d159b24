"""Trial: do rests in the training excitation pin the extracted V0 of ``gamma5-lowpass``?

Why: the Table 3.3 analog's ``gamma5-lowpass`` meets the V0 targets (mean of the branches within
10 mV of the true OCV, each branch within 20 mV, MAE over SoC 0.1-0.9) at 15 and 25 °C but not
at 35 °C (``experiments/exp_lmn.py --stage lab``). Its training excitation never rests more than
2 s, so V0 (the network at zero current, every low pass at zero) is an extrapolation.

Fits of ``gamma5-lowpass`` at an equal budget (ten runs of 2000 s at 12.5..35 °C):

* ``random``: the Table 3.3 analog's training runs (the lab's random excitation, seeds 100..109);
* ``rests at T, r s per 150 s``: the same, but at the temperatures T the run is replaced by one
  of equal length whose random excitation (seed 700 + the temperature's index) is interrupted
  every 150 s by a rest of r s (2000 s in all: the excitation is shortened to make room);
* ``random, --seed-base seeds``: the Table 3.3 analog's runs drawn with other seeds (how much
  the realisation alone moves the V0 errors);
* ``with more realisations``: the Table 3.3 analog's runs and those of each ``--union-bases``
  (default ``--seed-base``) together (two or more times the budget: does more data of the same
  design average the realisation out?); ``other realisations only``: the latter alone.

Reported: the V0 errors at 15 / 25 / 35 °C (``_lmn_lab.ocv_check``, as the results page) and the
free-run NRMSE on a SoC validation signal at 22.5 °C, seed 1, which no results page reports.
The V0 errors are against the virtual cell's true OCV, not a validation file. ``--seed-base``
draws other excitations for the runs with rests (the check that a design, not a realisation,
made the difference).

``--structure gamma5`` fits the dissertation's Γ5 instead.

Run: ``NRMM_CACHE=.cache/nrmm-lab python tools/v0_rest_trial.py [--seed-base 700]
[--variants 0 2] [--structure gamma5] [--union-bases 800 900]`` (lab runs cached; a fit of
about 1 min CPU per variant and budget).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

import numpy as np
from _lmn_lab import LAB_TEMPS, OCV_TEMPS, lab_training_runs, ocv_check

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.structures import GAMMA5, GAMMA5_LOWPASS
from nrmm.lab import run_signal
from nrmm.lab.excitation import Signal, random_excitation
from nrmm.signals import error_metrics

TAU_S = 11.2  # the lab stage's relaxation time constant (its results page)
RUN_S, EVERY_S = 2000.0, 150.0
VARIANTS = (  # (name, temperatures with rests, rest length in s)
    ("random", (), 0.0),
    ("rests at 15/25/35 °C, 50 s", (15.0, 25.0, 35.0), 50.0),
    ("rests at all ten, 50 s", LAB_TEMPS, 50.0),
    ("rests at all ten, 25 s", LAB_TEMPS, 25.0),
    ("random, --seed-base seeds", LAB_TEMPS, 0.0),  # the realisation alone, no rests
    ("with more realisations", (), 0.0),  # the standard runs and --union-bases' together
    ("other realisations only", (), 0.0),  # --union-bases' runs without the standard ones
)
UNION, OTHERS = len(VARIANTS) - 2, len(VARIANTS) - 1


def rest_run(temperature_degC: float, rest_s: float, seed_base: int = 700) -> object:
    """The random excitation with a rest of ``rest_s`` after every EVERY_S of it, RUN_S in all."""
    seed = seed_base + LAB_TEMPS.index(temperature_degC)
    if rest_s == 0.0:  # the lab's random run, as the Table 3.3 analog's but of other seeds
        return run_signal("random", temperature_degC, seed, duration_s=RUN_S)
    excitation_s = RUN_S * EVERY_S / (EVERY_S + rest_s)
    base = random_excitation(duration_s=round(excitation_s, 2), seed=seed)
    every, rest = round(EVERY_S / base.dt_s), np.zeros(round(rest_s / base.dt_s))
    pieces = []
    for start in range(0, base.current_A.size, every):
        pieces += [base.current_A[start : start + every], rest]
    signal = Signal(
        "random-rests",
        base.dt_s,
        np.concatenate(pieces),
        base.initial_soc,
        params={**base.params, "every_s": EVERY_S, "rest_s": rest_s},
    )
    return run_signal("random-rests", temperature_degC, seed, signal=signal)


STRUCTURES = {"gamma5-lowpass": GAMMA5_LOWPASS, "gamma5": GAMMA5}


def fit(runs: list, structure: str = "gamma5-lowpass") -> tuple[LmnCellModel, float]:
    cpu = time.process_time()
    model = LmnCellModel(STRUCTURES[structure], dt_s=0.01, relaxation_time_constant_s=TAU_S).fit(
        runs
    )
    return model, time.process_time() - cpu


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed-base", type=int, default=700, help="seeds of the runs with rests")
    parser.add_argument("--structure", choices=tuple(STRUCTURES), default="gamma5-lowpass")
    parser.add_argument(
        "--union-bases", type=int, nargs="+", default=None,
        help="seed bases of the extra realisations (variants 5, 6; default --seed-base)",
    )  # fmt: skip
    parser.add_argument(
        "--variants", type=int, nargs="+", default=None, help="indices into VARIANTS (all)"
    )
    args = parser.parse_args()
    standard = lab_training_runs()
    validation = run_signal("soc-validation", 22.5, seed=1)
    measured = validation["voltage_V"].to_numpy(float)
    print(f"V0 MAE (mV) at {' / '.join(f'{t:g}' for t in OCV_TEMPS)} °C; NRMSE on the SoC "
          "validation at 22.5 °C, seed 1")  # fmt: skip
    for index, (name, temps, rest_s) in enumerate(VARIANTS):
        if args.variants is not None and index not in args.variants:
            continue
        runs = list(standard)
        for t in temps:
            runs[LAB_TEMPS.index(t)] = rest_run(t, rest_s, args.seed_base)
        if index in (UNION, OTHERS):
            bases = args.union_bases or [args.seed_base]
            more = [rest_run(t, 0.0, base) for base in bases for t in LAB_TEMPS]
            runs = more if index == OTHERS else runs + more
        model, cpu_s = fit(runs, args.structure)
        mae = ocv_check(model)["mae_mV"]
        nrmse = error_metrics(measured, model.simulate(validation))["nrmse"]
        parts = "; ".join(
            f"{branch} {' / '.join(f'{v:.1f}' for v in mae[branch])}"
            for branch in ("mean", "discharge", "charge")
        )
        print(f"  {name:<28} {parts}; NRMSE {100 * nrmse:.2f} %  (fit {cpu_s:.0f} s CPU)",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
