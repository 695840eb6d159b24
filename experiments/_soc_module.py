"""The module stages of ``experiments/exp_soc.py``: Table 3.4 and Fig. 3.20/3.21 analogs on the
virtual 192S2P module (section 3.6, 3.7.1).

The module (:class:`nrmm.lab.module.ModuleConfig` defaults): 192S2P of the virtual Cell B, its
384 cells drawn with a capacity σ of 2 % and a DC-resistance σ of 5 % (seed 0), binned into eight
representative-cell classes, 40 mΩ connection resistance, a 0.5 V voltage sensor offset. Every
measurement starts from a balanced full charge (section 3.1.1) and is cached in the lab cache.

Training (``module`` stage): a module-level random excitation whose currents span the
validation's (−22C .. +14C of the 8.8 Ah module, levels held 0.1-2 s, SoC walking between 45 and
90 %), and, for comparison, the dissertation's step set at three levels (±0.5C/1C/2C, Fig. 3.15).
Cell models under the Σ: the lab Γ5, the current-partitioned LMN-I
(:func:`current_partitioned_structure`, fitted on the lab stage's cell training run),
``exp_lmn.py``'s ``gamma5-lowpass`` where it exists, and, as a bound without cell-model error,
the nominal virtual cell itself (:class:`NominalCell`).
Validation: the module SoC validation signal (its first ``MODULE_CHECK_S`` seconds from 85 %),
never trained on. The Σ the ``module-soc`` stage estimates through is chosen on the training
signal only: each Σ scored by threefold cross-validation on it (and the cell model with the
better best Σ); the observer's process noise Q is tuned on the training signal too.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

MODULE_SEED = 0
MODULE_OFFSET_V = 0.5
MODULE_CHECK_S = 1200.0
TRAIN_S = 900.0
TRAIN_SEED = 11
TRAIN_CRATES = (22.0, 14.0)  # largest discharge, charge: the validation's −22C / +13.7C
TRAIN_SOC_RANGE = (0.45, 0.9)
CELL_TRAIN = {"name": "random", "temperature_degC": 25.0, "seed": 105, "duration_s": 2000.0}
LOWPASS_MODEL = "lab_gamma5-lowpass.json"  # exp_lmn.py's, a cell model of the module stages
MODULE_SOC_OFFSET = 0.3  # start the module observer 30 % below the true SoC
MODULE_SOC_Q = (0.01, 0.1, 1.0)
MODULE_Q_GRID = (0.001, 0.003, 0.01, 0.03, 0.1)  # tuned on the training signal


def current_partitioned_structure():
    """The LMN-I: local equivalent circuits (SoC, current and the current low-passed at 3, 30,
    300 s; no output feedback) partitioned by SoC, by the hysteresis branch and by the current,
    the current prepartitioned into four equal ranges, M = 30. The Γ5's local models are linear
    in the current, the virtual cell's overpotential is not. Chosen on a tuning signal that is
    neither trained on nor reported (the cell's SoC validation signal with seed 5, 1200 s, at
    25 °C): free-run RMSE 10.8 mV against 36.1 mV for the Γ5 (M = 10); a current partition
    LOLIMOT may split but that starts whole gave 29-35 mV, four ranges with M = 24 11.0 mV, six
    with M = 30 14.2 mV."""
    from nrmm.battery.models.structures import PLANT_LFP, PartitionTerm

    return PLANT_LFP.with_changes(
        name="lab-lfp-current",
        partitions=(
            PartitionTerm("soc_counted", 0.4),
            PartitionTerm("hyst", 0.05, cuts=(0.0,), splittable=False),
            PartitionTerm("current_A", 0.6, n_initial=4),
        ),
        n_local_models=30,
        description="Z = [SoC, hyst halves, current in four ranges], Q = PLANT_LFP's",
    )


def fit_current_partitioned(out: Path):
    """The LMN-I fitted on the lab stage's training run of the nominal cell (cached lab run);
    saved as ``out/module_cell_lmn.json``."""
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.io import save_model
    from nrmm.lab import run_signal

    train = run_signal(**CELL_TRAIN)
    model = LmnCellModel(current_partitioned_structure()).fit(train)
    out.mkdir(parents=True, exist_ok=True)
    save_model(model, out / "module_cell_lmn.json")
    return model


def settings() -> dict[str, Any]:
    """What the module stages compute with, beyond the model files (their cache key)."""
    from nrmm.lab.module import ModuleConfig

    return {"module": ModuleConfig(seed=MODULE_SEED).to_dict(), "offset_V": MODULE_OFFSET_V,
            "check_s": MODULE_CHECK_S, "train_s": TRAIN_S, "train_seed": TRAIN_SEED,
            "train_crates": TRAIN_CRATES, "train_soc_range": TRAIN_SOC_RANGE,
            "soc_offset": MODULE_SOC_OFFSET, "soc_q": MODULE_SOC_Q, "q_grid": MODULE_Q_GRID,
            "cell_train": CELL_TRAIN,
            "lmn_i": repr(current_partitioned_structure())}  # fmt: skip


def step_set(capacity_Ah: float, dt_s: float) -> np.ndarray:
    """Step profile at three current levels (Fig. 3.15): ±0.5C, ±1C, ±2C, 30 s each, 30 s rest."""
    pieces = []
    for crate in (0.5, 1.0, 2.0):
        for sign in (-1.0, 1.0, -1.0, 1.0, -1.0):
            pieces += [np.full(round(30.0 / dt_s), sign * crate * capacity_Ah)]
            pieces += [np.zeros(round(30.0 / dt_s))]
    return np.concatenate(pieces)


def random_set(capacity_Ah: float, dt_s: float) -> np.ndarray:
    """Module-level random excitation over the validation's current range."""
    from nrmm.lab.excitation import random_excitation

    signal = random_excitation(
        capacity_Ah, dt_s, TRAIN_S, *TRAIN_CRATES, soc_range=TRAIN_SOC_RANGE,
        initial_soc=TRAIN_SOC_RANGE[1], seed=TRAIN_SEED,
    )  # fmt: skip
    return signal.current_A


def module_data(models: Path, out: Path) -> dict[str, Any]:
    """Cell model, module config, training tables and validation table of the module stages.

    The cell Γ5 is ``exp_lmn.py``'s lab model (M = 30, ten temperatures) when it exists, else
    the ``lab`` stage's (M = 10, 25 °C).
    """
    from nrmm.battery.models.io import load_model
    from nrmm.lab.module import ModuleConfig, cached_measure_module
    from nrmm.lab.runs import build_signal, cached_capacity_check

    lmn_path = models / "lab_gamma5.json"
    if not lmn_path.exists():
        lmn_path = out / "lab_gamma5.json"
    if not lmn_path.exists():
        raise SystemExit(
            f"missing {lmn_path}: run `python experiments/exp_soc.py --stage lab` (or "
            "`python experiments/exp_lmn.py --stage lab`) first"
        )
    cell_model = load_model(lmn_path)
    config = ModuleConfig(seed=MODULE_SEED)
    capacity = config.n_parallel * cached_capacity_check().capacity_Ah
    dt_s = cell_model.dt_s_

    def measure(current: np.ndarray, initial_soc: float, seed: int) -> Any:
        table = cached_measure_module(
            config, current, dt_s, initial_soc, capacity,
            voltage_offset_V=MODULE_OFFSET_V, seed=seed,
        )  # fmt: skip
        table.attrs["soc_start"] = float(table["soc"].iloc[0])
        return table

    nominal = config.nominal_capacity_Ah
    check_signal = build_signal("soc-validation", nominal, seed=0)
    signals = {  # name: (commanded current, start SoC, sensor seed)
        "random": (random_set(nominal, dt_s), TRAIN_SOC_RANGE[1], 1),
        "steps": (step_set(nominal, dt_s), 0.7, 3),
        "check": (check_signal.current_A[: round(MODULE_CHECK_S / dt_s)], 0.85, 2),
    }
    tables = {name: measure(*signal) for name, signal in signals.items()}
    cell_models = {"Γ5": cell_model, "LMN-I": fit_current_partitioned(out)}
    lowpass_path = models / LOWPASS_MODEL
    if lowpass_path.exists():  # exp_lmn.py's gamma5-lowpass (M = 30, ten temperatures)
        cell_models["gamma5-lowpass"] = load_model(lowpass_path)
    return {"cell_model": cell_model, "cell_models": cell_models, "config": config,
            "check": tables.pop("check"), "train": tables, "signals": signals,
            "path": lmn_path}  # fmt: skip


def _errors(model, table) -> dict[str, float]:
    from nrmm.signals import error_metrics

    warm = model.cell_model.warmup_samples
    return error_metrics(table["voltage_V"].to_numpy(float)[warm:], model.simulate(table)[warm:])


def _thirds(table) -> list:
    """``table`` cut into three consecutive parts (each its own record, attrs kept)."""
    parts = []
    for rows in np.array_split(np.arange(len(table)), 3):
        part = table.iloc[rows].reset_index(drop=True)
        part.attrs = dict(table.attrs)
        parts.append(part)
    return parts


def choose_sigma(cell_model, config, train) -> dict[str, Any]:
    """Each Σ scored by threefold cross-validation on ``train``: fitted on two of its thirds,
    NRMSE on the third left out, averaged over the three."""
    from nrmm.battery.models.module import MODULE_MODELS, ModuleModel

    parts = _thirds(train)
    scores = {}
    for kind in MODULE_MODELS:
        fold = []
        for k, held_out in enumerate(parts):
            model = ModuleModel(cell_model, config.n_series, config.n_parallel, kind)
            model.fit([p for j, p in enumerate(parts) if j != k])
            fold.append(_errors(model, held_out)["nrmse"])
        scores[kind] = float(np.mean(fold))
    return {"held_out_nrmse": scores, "best": min(scores, key=scores.get)}


def _spread(config) -> dict[str, Any]:
    """The drawn cells' spread (relative σ), the representative classes, and the module
    resistance a Σ on the nominal cell should find: the connection resistance plus the classes'
    contact-resistance excess over the nominal cell's, ``Σ_k n_k (r_k − r) / p``."""
    from nrmm.lab.module import module_cells, representative_classes

    cells = module_cells(config)
    capacity = np.array([c.capacity_factor for c in cells])
    contact = np.array([c.contact_resistance_ohm for c in cells])
    dc = config.cell_dc_resistance_ohm - config.cell.contact_resistance_ohm + contact
    classes = [{"capacity_factor": c.cell.capacity_factor, "n_groups": c.n_groups,
                "contact_resistance_ohm": c.cell.contact_resistance_ohm}
               for c in representative_classes(config)]  # fmt: skip
    excess = sum(c["n_groups"] * (c["contact_resistance_ohm"] - config.cell.contact_resistance_ohm)
                 for c in classes) / config.n_parallel  # fmt: skip
    return {"capacity_sd": float(capacity.std(ddof=1) / capacity.mean()),
            "dc_resistance_sd": float(dc.std(ddof=1) / dc.mean()), "classes": classes,
            "expected_resistance_ohm": config.connection_resistance_ohm + excess}  # fmt: skip


def _sigma_rows(cell_model, config, train, check) -> dict[str, dict[str, Any]]:
    from nrmm.battery.models.module import MODULE_MODELS, ModuleModel

    rows = {}
    for kind in MODULE_MODELS:
        model = ModuleModel(cell_model, config.n_series, config.n_parallel, kind).fit(train)
        rows[kind] = {**_errors(model, check), **model.parameters(),
                      "train_nrmse": _errors(model, train)["nrmse"]}  # fmt: skip
    return rows


def stage_module(models: Path, out: Path) -> dict[str, Any]:
    """Table 3.4 analog: Σ1..Σ4 per cell model and training set, NRMSE on the validation."""
    data = module_data(models, out)
    config, check, train = data["config"], data["check"], data["train"]
    cells = data["cell_models"]
    random = (f"random excitation {TRAIN_S:.0f} s, −{TRAIN_CRATES[0]:g}C .. "
              f"+{TRAIN_CRATES[1]:g}C, SoC {100 * TRAIN_SOC_RANGE[0]:.0f}..."
              f"{100 * TRAIN_SOC_RANGE[1]:.0f} %, seed {TRAIN_SEED}")  # fmt: skip
    cases = {  # label: (cell model, training set, description)
        "Γ5, random": (cells["Γ5"], "random", f"lab Γ5, trained on the {random}"),
        "Γ5, steps": (cells["Γ5"], "steps",
                      "lab Γ5, trained on steps ±0.5C/1C/2C, 30 s + 30 s rest, from SoC 70 %"),
        "LMN-I, random": (cells["LMN-I"], "random",
                          f"current-partitioned LMN (LMN-I), trained on the {random}"),
        **({"gamma5-lowpass, random": (cells["gamma5-lowpass"], "random",
                                       f"exp_lmn.py's gamma5-lowpass (M = 30, ten temperatures) "
                                       f"as the cell model, the Σ trained on the {random}")}
           if "gamma5-lowpass" in cells else {}),
        "nominal cell, random": (nominal_cell(data), "random",
                                 "the nominal virtual cell itself (PyBaMM, ideal sensors) in "
                                 f"place of a cell model, no cell-model error; the {random}"),
    }  # fmt: skip
    spread = _spread(config)
    crates = (check["current_A"].min(), check["current_A"].max())
    choice = {name: choose_sigma(cells[name], config, train["random"]) for name in cells}
    return {
        "config": config.to_dict(),
        "spread": spread,
        "voltage_offset_V": MODULE_OFFSET_V,
        "train": {label: case[2] for label, case in cases.items()},
        "check": f"SoC validation (module), first {MODULE_CHECK_S:.0f} s from 85 %",
        "check_crate": [float(c / config.nominal_capacity_Ah) for c in crates],
        "cell_model": str(data["path"]),
        "choice": choice,
        "chosen_cell_model": min(choice, key=lambda n: min(choice[n]["held_out_nrmse"].values())),
        "diagnosis": {
            name: diagnosis(data, cells[name], spread["expected_resistance_ohm"]) for name in cells
        },
        "models": {
            label: _sigma_rows(cell, config, train[set_name], check)
            for label, (cell, set_name, _) in cases.items()
        },
    }


class NominalCell:
    """The nominal virtual cell itself as the Σ's cell model: no cell-model error, so what the
    Σ leaves is the module terms and the class spread. Its voltages are measured (ideal
    sensors, the module's procedure) on the commanded cell current of each module table and
    looked up by that table's cell current."""

    def __init__(self, warmup_samples: int) -> None:
        self.warmup_samples = warmup_samples
        self._voltages: dict[str, np.ndarray] = {}

    @staticmethod
    def _key(cell_current_A: np.ndarray) -> str:
        import hashlib

        return hashlib.sha256(np.ascontiguousarray(cell_current_A, float).tobytes()).hexdigest()

    def add(self, module_table, voltage_V: np.ndarray, n_parallel: int) -> None:
        """The nominal cell's voltage for ``module_table`` (the cell current ``I / p``)."""
        self._voltages[self._key(module_table["current_A"].to_numpy(float) / n_parallel)] = (
            np.asarray(voltage_V, float)
        )

    def simulate(self, cell_table, y_init=None) -> np.ndarray:
        """The stored voltage of this cell table (``y_init`` unused: no model state)."""
        key = self._key(cell_table["current_A"].to_numpy(float))
        if key not in self._voltages:
            raise KeyError("NominalCell: no nominal-cell measurement for this table")
        return self._voltages[key]


def nominal_cell(data: dict[str, Any]) -> NominalCell:
    """:class:`NominalCell` for the tables of :func:`module_data`."""
    from dataclasses import replace

    from nrmm.lab.module import cached_measure_module
    from nrmm.lab.sensors import IDEAL_SENSORS

    config = data["config"]
    single = replace(config, n_series=1, n_parallel=1, capacity_sd=0.0, resistance_sd=0.0,
                     n_classes=1, connection_resistance_ohm=0.0)  # fmt: skip
    oracle = NominalCell(data["cell_model"].warmup_samples)
    p = config.n_parallel
    tables = {**data["train"], "check": data["check"]}
    for name, table in tables.items():
        current, initial_soc, _ = data["signals"][name]
        cell = cached_measure_module(
            single, current / p, data["cell_model"].dt_s_, initial_soc,
            table.attrs["capacity_Ah"] / p, sensors=IDEAL_SENSORS,
        )  # fmt: skip
        oracle.add(table, cell["voltage_V"].to_numpy(float), p)
    return oracle


CURRENT_BINS_C = (-30.0, -5.0, -0.5, 0.5, 5.0, 30.0)  # C-rate bins of the diagnosis


def diagnosis(data: dict[str, Any], cell_model, expected_resistance_ohm: float) -> dict[str, Any]:
    """What limits Σ2..Σ4 on a cell model, on the validation table: the RMS of the module terms
    a Σ can remove (``R I + V_off``, the expected R) against the cell model's error, ``Σ_k n_k
    V_k − n V_model`` (true class cell voltages, so sensors excluded), the share of it a least-
    squares ``R I + V_off`` removes, and its mean per current bin."""
    from nrmm.battery.models.module import ModuleModel

    config, check = data["config"], data["check"]
    groups = check.attrs["class_groups"]
    true_cells = sum(n * check[f"cell_voltage_class{k}_V"].to_numpy(float)
                     for k, n in enumerate(groups))  # fmt: skip
    gamma = ModuleModel(cell_model, config.n_series, config.n_parallel, "sigma1")
    warm = cell_model.warmup_samples
    error = (true_cells - gamma.fit(check).series_voltage(check))[warm:]
    current = check["current_A"].to_numpy(float)[warm:]
    terms = expected_resistance_ohm * current + MODULE_OFFSET_V
    crate = current / config.nominal_capacity_Ah
    bins = []
    for low, high in itertools.pairwise(CURRENT_BINS_C):
        inside = (crate >= low) & (crate < high)
        mean = float(error[inside].mean()) if inside.any() else None
        bins.append({"from_C": low, "to_C": high, "share": float(inside.mean()),
                     "mean_error_V": mean})  # fmt: skip
    design = np.column_stack([current, np.ones_like(current)])
    left = error - design @ np.linalg.lstsq(design, error, rcond=None)[0]
    return {"terms_rms_V": float(np.sqrt(np.mean(terms**2))),
            "absorbed_share": float(1.0 - np.mean(left**2) / np.mean(error**2)),
            "gamma_error_rms_V": float(np.sqrt(np.mean(error**2))),
            "gamma_error_mean_V": float(error.mean()), "bins": bins}  # fmt: skip


def _module_terms(model, current: np.ndarray) -> np.ndarray:
    """The identified module terms ``R I + V_off`` of a fitted Σ (per current sign for Σ4)."""
    branch = np.where(current > 0.0, 0, 1)
    return model.resistance_ohm_[branch] * current + model.offset_V_[branch]


def _sigma_cells(cell_model, config, train, check) -> tuple[dict, dict]:
    """The cell table of each Σ relation on ``check`` (fitted on ``train``) and its terms."""
    from nrmm.battery.models.module import MODULE_MODELS, ModuleModel

    current = check["current_A"].to_numpy(float)
    cells, relations = {}, {}
    for kind in MODULE_MODELS:
        model = ModuleModel(cell_model, config.n_series, config.n_parallel, kind).fit(train)
        cell = model.cell_table(check)
        volts = check["voltage_V"].to_numpy(float) - _module_terms(model, current)
        cell["voltage_V"] = volts / model.n_series
        cells[kind], relations[kind] = cell, model.parameters()
    return cells, relations


def tune_q(model, config, train, kind: str, run) -> tuple[list[dict[str, Any]], float]:
    """The observer's process noise Q from :data:`MODULE_Q_GRID` with the smallest RMSE after
    entry on the training signal itself (through the Σ ``kind`` fitted on it), from its true
    start minus ``MODULE_SOC_OFFSET``, among those that first enter the 2 % band within
    ``ENTRY_LIMIT_S`` (the rule of the Panasonic tuning)."""
    from nrmm.battery.estimation.runs import ENTRY_LIMIT_S

    cells, _ = _sigma_cells(model, config, train, train)
    start = float(train["soc"].iloc[0]) - MODULE_SOC_OFFSET
    tuning = []
    for q in MODULE_Q_GRID:
        errors, _ = run(model, "fuzzy", [cells[kind]], start, process_noise=q)
        tuning.append({"q": q, **errors})
        print(
            f"module tuning Q {q}: {errors['rmse_after_entry']}, "
            f"entry {errors['first_entry_time_s']} s"
        )
    scored = [r for r in tuning if r["entered_in_time"]]
    if not scored:
        raise RuntimeError(
            f"tune_q: no Q of {MODULE_Q_GRID} enters the 2 % band within {ENTRY_LIMIT_S:.0f} s "
            "on the training signal"
        )
    return tuning, float(min(scored, key=lambda r: r["rmse_after_entry"])["q"])


def stage_module_soc(models: Path, out: Path, run, lab_q: float) -> dict[str, Any]:
    """Fig. 3.20/3.21 analog on the virtual module: the fuzzy observer works on one cell's
    signals, so it runs through the Σ relation: ``I_cell = I / p`` (eq. 2.26),
    ``V_cell = (V − R I − V_off) / n`` (eq. 2.25-2.30, R and V_off identified on the random
    training set), on each cell model at the lab tuning; the Q sweep and the convergence runs
    through the cell model and Σ chosen on the training signal. ``run(model, method, records,
    soc_init, column=..., **options)`` is the experiment's estimator run (errors, trace)."""
    from nrmm.battery.estimation.runs import ENTRY_LIMIT_S

    data = module_data(models, out)
    config, check, train = data["config"], data["check"], data["train"]["random"]
    true_init = float(check["soc"].iloc[0])
    start = true_init - MODULE_SOC_OFFSET
    choice = {name: choose_sigma(m, config, train) for name, m in data["cell_models"].items()}
    chosen = min(choice, key=lambda n: min(choice[n]["held_out_nrmse"].values()))
    runs, relations, cells = [], {}, {}
    for name, cell_model in data["cell_models"].items():  # every Σ relation at the lab tuning
        cells[name], relations[name] = _sigma_cells(cell_model, config, train, check)
        for kind, cell in cells[name].items():
            errors, trace = run(cell_model, "fuzzy", [cell], start, process_noise=lab_q)
            runs.append({"cell_model": name, "relation": kind, "q": lab_q,
                         "initial_soc": start, **errors, "trace": trace})  # fmt: skip
            print(f"module {name} {kind}: rmse after entry {errors['rmse_after_entry']}")
    best, model = choice[chosen]["best"], data["cell_models"][chosen]
    tuning, tuned_q = tune_q(model, config, train, best, run)
    q_runs = []
    for q in sorted({*MODULE_SOC_Q, tuned_q}):  # Fig. 3.20 analog
        errors, trace = run(model, "fuzzy", [cells[chosen][best]], start, process_noise=q)
        q_runs.append({"q": q, **errors, "trace": trace})
        print(f"module Q {q}: rmse after entry {errors['rmse_after_entry']}", flush=True)
    conv = []
    for q in (tuned_q, 1.0):  # Fig. 3.21 analog
        for init in (0.0, 2.0):
            errors, trace = run(model, "fuzzy", [cells[chosen][best]], init,
                                column="soc_internal", process_noise=q)  # fmt: skip
            conv.append({"q": q, "initial_soc": init, **errors, "trace": trace})
            print(f"module Q {q} init {init}: {errors['convergence_time_s']} s", flush=True)
    return {
        "config": config.to_dict(),
        "voltage_offset_V": MODULE_OFFSET_V,
        "cell_model": str(data["path"]),
        "check": f"SoC validation (module), first {MODULE_CHECK_S:.0f} s from 85 %",
        "true_initial_soc": true_init,
        "relations": relations,
        "choice": choice,
        "chosen_cell_model": chosen,
        "best_relation": best,
        "q_tuning": tuning,
        "tuned_q": tuned_q,
        "entry_limit_s": ENTRY_LIMIT_S,
        "runs": runs,
        "q_runs": q_runs,
        "convergence": conv,
    }
