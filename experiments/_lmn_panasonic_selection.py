"""The choice of the Panasonic LMN's settings on two folds of the training data (``exp_lmn.py
--stage panasonic --part selection``).

Each fold trains on three of the four training drive cycles (every temperature) and the HPPC
levels of one parity, and checks on the fourth cycle and the HPPC levels of the other parity
(whole, untrimmed): never on a validation file.

* fold 1: train Cycle_1, 2, 3 + HPPC levels of even index; check Cycle_4 + odd levels;
* fold 2: train Cycle_1, 2, 4 + HPPC levels of odd index; check Cycle_3 + even levels.

A candidate replaces the preset (the first candidate) only if its mean held-out NRMSE is lower
on **both** folds, each time by more than the tie margin (:func:`choose`). Every fit is cached
on its own (``panasonic_fold<k>_<candidate>.json``), keyed by the fold, the structure and the
settings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from _lmn_panasonic_data import (
    PAN_TEMPS,
    REST_KEEP_S,
    cached,
    errors,
    file_records,
    hppc_levels,
    make_ecm,
    make_lmn,
    slug,
    weighted_training,
)

from nrmm.battery.models.cell import trim_training_rests
from nrmm.battery.models.features import (
    HYST_COLUMN,
    KNEE_COLUMN,
    OCV_COLUMN,
    SOC_COLUMN,
    knee_column,
    lowpass_column,
)
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import (
    PANASONIC_18650PF,
    PANASONIC_18650PF_SOC,
    PartitionTerm,
)

TIE_PCT = 0.05  # %-points: smaller differences are within the spread between the check files


@dataclass(frozen=True)
class Fold:
    """One split of the training data."""

    name: str
    train_cycles: tuple[str, ...]
    train_parity: int
    check_cycle: str

    @property
    def check_parity(self) -> int:
        return 1 - self.train_parity

    def describe(self) -> dict[str, Any]:
        return {
            "train_cycles": list(self.train_cycles),
            "train_hppc_parity": self.train_parity,
            "check_cycle": self.check_cycle,
            "check_hppc_parity": self.check_parity,
        }


FOLDS = (
    Fold("fold 1", ("Cycle_1", "Cycle_2", "Cycle_3"), 0, "Cycle_4"),
    Fold("fold 2", ("Cycle_1", "Cycle_2", "Cycle_4"), 1, "Cycle_3"),
)
PARITY = ("even", "odd")


def check_sets(fold: Fold, cap: float) -> dict[str, list]:
    sets = {f"{t} {fold.check_cycle}": list(file_records(t, fold.check_cycle, cap))
            for t in PAN_TEMPS}  # fmt: skip
    sets |= {f"{t} HPPC {PARITY[fold.check_parity]}": hppc_levels(t, cap, fold.check_parity)
             for t in PAN_TEMPS}  # fmt: skip
    return sets


def candidates() -> dict[str, tuple[Any, dict[str, Any], float]]:
    """Structures and fit settings compared on the folds
    (name: (structure, LmnCellModel keyword arguments, weight of the pulse-test records)).

    The first is the preset (the default of ``nrmm battery identify``): the C/20 OCV curve in
    Q with the knee products; the next vary its knee (s_0, the products of every low pass) and
    the pulse tests' weight. Then the structure with the SoC itself in Q
    (``panasonic18650pf-soc``, the fuzzy observer's form, the preset before the curve); the
    others vary one of its choices, aimed at what it leaves: a bias on the drive cycles that
    the pulse tests' rests pull one way (the pulse-test weights), slow polarisation beyond
    300 s (a 3000 s low pass), too few local models for the cool cell (a temperature
    prepartition, more local models), an overfitting refinement (LOLIMOT alone), the end of
    discharge, where the drive cycles' largest errors are (Shepherd's knee terms,
    ``knee_soc``), SoC resolution at every temperature (a SoC prepartition, as the ECM's grid
    has), a state that separates charge from discharge (the hysteresis state in Q), local
    models that interpolate between temperatures (the cell temperature in Q), a stronger
    ridge of every local model towards the global linear one (``regularization``, per sample
    of the local model; the default 1e-6 only keeps the normal equations regular: narrow local
    models at low SoC hold the knee terms nearly collinear with their affine SoC and current
    terms, and the ridge damps those directions), and the OCV curve of the C/20 test in Q (in
    place of the SoC or beside it, with and without the knee terms): local models whose SoC
    response has the measured curve's shape, its knee included, where the drive cycles of a
    temperature do not reach it."""
    soc_preset = PANASONIC_18650PF_SOC
    soc, temp = soc_preset.partitions
    slow = _with_lowpasses(soc_preset, (3.0, 30.0, 300.0, 3000.0))
    decades = _with_lowpasses(soc_preset, (1.0, 10.0, 100.0, 1000.0))
    on_curve = _with_ocv_curve(soc_preset, replace_soc=True)
    knee_currents = ("current_A", lowpass_column(30.0))
    return {
        "preset": (PANASONIC_18650PF, {}, 1.0),
        **{
            f"preset, knee s_0 {s0:g}": (PANASONIC_18650PF.with_changes(knee_soc=s0), {}, 1.0)
            for s0 in (0.05, 0.2)
        },
        "preset + κ·i_3s, κ·i_300s": (
            _with_terms(
                PANASONIC_18650PF,
                *(InputTerm(knee_column(lowpass_column(t)), 0, delay=1) for t in (3.0, 300.0)),
            ),
            {},
            1.0,
        ),
        "preset, pulse tests weighted 0.5": (PANASONIC_18650PF, {}, 0.5),
        "SoC in Q": (soc_preset, {}, 1.0),
        "SoC in Q, drive cycles only": (soc_preset, {}, 0.0),
        "SoC in Q, pulse tests weighted 0.5": (soc_preset, {}, 0.5),
        "SoC in Q, pulse tests weighted 0.25": (soc_preset, {}, 0.25),
        "SoC in Q, low passes 3/30/300/3000 s": (slow, {}, 1.0),
        "SoC in Q, low passes 1/10/100/1000 s": (decades, {}, 1.0),
        "SoC in Q, temperature prepartition 4": (
            soc_preset.with_changes(
                partitions=(soc, PartitionTerm(temp.column, temp.k_sigma, (), 4))
            ),
            {},
            1.0,
        ),
        "SoC in Q, k_σ 0.3": (
            soc_preset.with_changes(
                partitions=(PartitionTerm(soc.column, 0.3), PartitionTerm(temp.column, 0.3))
            ),
            {},
            1.0,
        ),
        "SoC in Q, M 40": (soc_preset.with_changes(n_local_models=40), {}, 1.0),
        "SoC in Q, LOLIMOT only (no refinement)": (soc_preset, {"refine_iterations": 0}, 1.0),
        "SoC in Q + knee terms (s_0 0.05; κ, κ·i)": (
            with_knee(soc_preset, ("current_A",)),
            {},
            1.0,
        ),
        **{
            f"SoC in Q + knee terms (s_0 {s0:g}; κ, κ·i, κ·i_30s)": (
                with_knee(soc_preset, knee_currents, s0),
                {},
                1.0,
            )
            for s0 in (0.05, 0.1, 0.2)
        },
        "SoC in Q + knee terms (s_0 0.1; κ, κ·i, κ·i_30s), pulse tests weighted 0.5": (
            with_knee(soc_preset, knee_currents, 0.1),
            {},
            0.5,
        ),
        "SoC in Q + knee terms (s_0 0.05; κ, κ·i_300s)": (
            with_knee(soc_preset, (lowpass_column(300.0),)),
            {},
            1.0,
        ),
        **{
            f"SoC in Q + knee terms (s_0 0.1; κ, κ·i, κ·i_30s), ridge {lam:g}": (
                with_knee(soc_preset, knee_currents, 0.1),
                {"regularization": lam},
                1.0,
            )
            for lam in (3e-5, 1e-4, 1e-3)
        },
        "SoC in Q, ridge 1e-4": (soc_preset, {"regularization": 1e-4}, 1.0),
        "SoC in Q, SoC prepartition 5": (_grid(soc_preset, 5, 1), {}, 1.0),
        "SoC in Q, SoC prepartition 5 × temperature 3": (_grid(soc_preset, 5, 3), {}, 1.0),
        "SoC in Q + hysteresis state": (
            _with_terms(soc_preset, InputTerm(HYST_COLUMN, 0)),
            {},
            1.0,
        ),
        "SoC in Q + cell temperature": (
            _with_terms(soc_preset, InputTerm(temp.column, 0)),
            {},
            1.0,
        ),
        "SoC in Q + cell temperature + knee terms (s_0 0.1; κ, κ·i, κ·i_30s)": (
            with_knee(_with_terms(soc_preset, InputTerm(temp.column, 0)), knee_currents, 0.1),
            {},
            1.0,
        ),
        "C/20 OCV curve in Q (in place of the SoC), no knee terms": (on_curve, {}, 1.0),
        "SoC and C/20 OCV curve in Q": (_with_ocv_curve(soc_preset, replace_soc=False), {}, 1.0),
        "C/20 OCV curve in Q + knee terms (s_0 0.1; κ, κ·i, κ·i_30s)": (
            with_knee(on_curve, knee_currents, 0.1),
            {},
            1.0,
        ),
    }


def _grid(structure, n_soc: int, n_temperature: int):
    """``structure`` with its SoC and temperature ranges prepartitioned into equal parts."""
    soc, temp = structure.partitions
    return structure.with_changes(
        partitions=(
            PartitionTerm(soc.column, soc.k_sigma, (), n_soc),
            PartitionTerm(temp.column, temp.k_sigma, (), n_temperature),
        )
    )


def _with_terms(structure, *terms: InputTerm):
    """``structure`` with ``terms`` added to Q."""
    return structure.with_changes(inputs=(*structure.inputs, *terms))


def with_knee(structure, currents: tuple[str, ...], knee_soc: float = 0.05, factor: bool = True):
    """``structure`` with ``κ`` (unless not ``factor``) and ``κ ·`` each of ``currents`` in Q
    (current terms delayed as the structure's current)."""
    products = tuple(InputTerm(knee_column(c), 0, delay=1) for c in currents)
    terms = ((InputTerm(KNEE_COLUMN, 0),) if factor else ()) + products
    return structure.with_changes(inputs=(*structure.inputs, *terms), knee_soc=knee_soc)


def _with_ocv_curve(structure, replace_soc: bool):
    """``structure`` with the C/20 OCV curve (the preset's) in Q, first, in place of the SoC
    or beside it."""
    kept = tuple(t for t in structure.inputs if not (replace_soc and t.column == SOC_COLUMN))
    return structure.with_changes(
        inputs=(InputTerm(OCV_COLUMN, 0), *kept), ocv_curve=PANASONIC_18650PF.ocv_curve
    )


def _with_lowpasses(structure, taus: tuple[float, ...]):
    fixed = [t for t in structure.inputs if not t.column.startswith("current_lp")]
    lows = tuple(InputTerm(lowpass_column(tau), 0, delay=1) for tau in taus)
    return structure.with_changes(inputs=(*fixed, *lows), lowpass_time_constants_s=taus)


def _scored(model, checks: dict[str, list]) -> dict[str, Any]:
    held = {name: errors(model, recs) for name, recs in checks.items()}
    return {"held_out": held, "mean_nrmse": float(np.mean([e["nrmse"] for e in held.values()]))}


def _fit_candidate(fold: Fold, name: str, cand: tuple, cap: float, tau: float) -> dict:
    structure, settings, pulse_weight = cand
    train, weights = weighted_training(fold.train_cycles, fold.train_parity, pulse_weight, cap)
    model = make_lmn(structure, cap, tau, **settings).fit(train, record_weights=weights)
    out = _scored(model, check_sets(fold, cap))
    out |= {
        "fit_cpu_s": model.fit_cpu_s_,
        "refinement": model.refinement_,
        "n_train_samples": int(model.training_["n_samples"]),
    }
    print(f"  {fold.name}, {name}: held-out mean NRMSE {100 * out['mean_nrmse']:.2f} %", flush=True)
    return out


def _fit_ecm(fold: Fold, pulses: bool, cap: float) -> dict[str, Any]:
    train, _ = weighted_training(fold.train_cycles, fold.train_parity, float(pulses), cap)
    model = make_ecm(cap).fit(trim_training_rests(train, REST_KEEP_S))
    return _scored(model, check_sets(fold, cap))


def candidate_config(fold: Fold, cand: tuple, cap: float, tau: float) -> dict[str, Any]:
    structure, settings, pulse_weight = cand
    return {
        "fold": fold.describe(),
        "structure": structure.to_dict(),
        "settings": settings,
        "pulse_weight": pulse_weight,
        "capacity_Ah": cap,
        "tau_s": tau,
    }


def selection(force: bool, cap: float, tau: float) -> dict[str, Any]:
    """Every candidate and both baselines trained and scored on every fold (candidate by
    candidate, both folds each): ``{fold name: {"candidates": ..., "baselines": ...}}``."""
    out: dict[str, Any] = {
        f.name: {"candidates": {}, "baselines": {}, "fold": f.describe()} for f in FOLDS
    }
    for name, cand in candidates().items():
        for k, fold in enumerate(FOLDS, start=1):
            out[fold.name]["candidates"][name] = cached(
                f"panasonic_fold{k}_{slug(name)}",
                force,
                lambda f=fold, n=name, c=cand: _fit_candidate(f, n, c, cap, tau),
                candidate_config(fold, cand, cap, tau),
            )
    for label, pulses in (("ecm2rc", False), ("ecm2rc + pulse tests", True)):
        for k, fold in enumerate(FOLDS, start=1):
            out[fold.name]["baselines"][label] = cached(
                f"panasonic_fold{k}_{slug(label)}",
                force,
                lambda f=fold, p=pulses: _fit_ecm(f, p, cap),
                {"fold": fold.describe(), "pulse_tests": pulses, "capacity_Ah": cap},
            )
    return out


def choose(sel: dict[str, Any], tie_pct: float = TIE_PCT) -> str:
    """The preset (first candidate) unless another's mean held-out NRMSE is lower on every
    fold by more than ``tie_pct`` %-points; of several such, the lowest mean over the folds."""
    folds = list(sel.values())
    names = list(folds[0]["candidates"])
    default = names[0]

    def means(name: str) -> list[float]:
        return [100 * f["candidates"][name]["mean_nrmse"] for f in folds]

    base = means(default)
    winners = [
        n for n in names[1:] if all(b - m > tie_pct for b, m in zip(base, means(n), strict=True))
    ]
    return min(winners, key=lambda n: float(np.mean(means(n)))) if winners else default


def held_out_bias(force: bool, cap: float, tau: float, soc_bands) -> dict[str, Any]:
    """Where on the fold's held-out drive cycle the preset and ``ecm2rc`` (trained as in the
    selection) err: mean and RMS free-run error (mV) by counted-SoC band, per temperature, and
    the lowest SoC the fold's training drive cycles reach there (``{fold name: ...}``)."""
    out = {}
    for k, fold in enumerate(FOLDS, start=1):

        def compute(fold: Fold = fold) -> dict[str, Any]:
            structure, settings, weight = candidates()["preset"]
            train, weights = weighted_training(fold.train_cycles, fold.train_parity, weight, cap)
            lmn = make_lmn(structure, cap, tau, **settings).fit(train, record_weights=weights)
            drive, _ = weighted_training(fold.train_cycles, fold.train_parity, 0.0, cap)
            ecm = make_ecm(cap).fit(trim_training_rests(drive, REST_KEEP_S))
            rows = {}
            for temp in PAN_TEMPS:
                recs = file_records(temp, fold.check_cycle, cap)
                soc = np.concatenate([lmn.features(r)[SOC_COLUMN].to_numpy(float) for r in recs])
                trained = [lmn.features(r)[SOC_COLUMN].min() for n in fold.train_cycles
                           for r in file_records(temp, n, cap)]  # fmt: skip
                rows[temp] = {"train_min_soc": float(min(trained))}
                for name, model in (("lmn", lmn), ("ecm2rc", ecm)):
                    err = 1e3 * np.concatenate([_tail_error(model, r) for r in recs])
                    rows[temp][name] = [_band_stats(err, soc, a, b) for a, b in soc_bands]
            return rows

        out[fold.name] = cached(
            f"panasonic_fold{k}_held_out_bias",
            force,
            compute,
            {
                "fold": fold.describe(),
                "capacity_Ah": cap,
                "tau_s": tau,
                "bands": soc_bands,
                "preset": PANASONIC_18650PF.to_dict(),
            },
        )
    return out


def _tail_error(model, record) -> np.ndarray:
    """Free-run error of ``record``, NaN over the model's warm-up samples."""
    err = model.simulate(record) - record["voltage_V"].to_numpy(float)
    err[: model.warmup_samples] = np.nan
    return err


def _band_stats(err: np.ndarray, soc: np.ndarray, lo: float, hi: float) -> dict | None:
    inside = (soc >= lo) & (soc < hi) & np.isfinite(err)
    if inside.sum() <= 100:
        return None
    e = err[inside]
    return {"mean_mV": float(e.mean()), "rms_mV": float(np.sqrt(np.mean(e**2))), "n": int(e.size)}
