"""The ``lab`` stage of ``exp_lmn.py``: the Table 3.3 analog on the virtual LFP cell.

Γ3, Γ4, Γ5 (Table 3.2), ``gamma5-bv`` (Γ5 with the asinh overpotential term), ``gamma5-lowpass``
(Γ5's partition with local equivalent circuits, no output feedback) and ``ecm2rc``, trained on
the lab's high-dynamic random excitation at the ten temperatures 12.5..35 °C (2000 s each),
validated on the temperature validation signal and the SoC validation signals at 20, 25 and
30 °C. Every model counts the SoC with the charge efficiency the lab's capacity check measured
(the tables state it). Also: each LMN's extracted V0 (``interpret.lookup_tables``) against the
virtual cell's true OCV (``nrmm.lab.true_ocv``), per hysteresis branch and their mean, and a
figure of the free-run errors and the V0 curves.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from _lmn_panasonic_data import OUT, cached, errors

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.interpret import lookup_tables
from nrmm.battery.models.io import load_model, save_model
from nrmm.battery.models.structures import GAMMA3, GAMMA4, GAMMA5, GAMMA5_BV, GAMMA5_LOWPASS

LAB_TEMPS = tuple(12.5 + 2.5 * k for k in range(10))
STRUCTURES = {"gamma3": GAMMA3, "gamma4": GAMMA4, "gamma5": GAMMA5, "gamma5-bv": GAMMA5_BV,
              "gamma5-lowpass": GAMMA5_LOWPASS, "ecm2rc": None}  # fmt: skip
OCV_SOC = np.round(np.arange(0.1, 0.901, 0.05), 3)
OCV_TEMPS = (15.0, 25.0, 35.0)
BRANCHES = {"discharge": "v0_discharge_V", "charge": "v0_charge_V", "mean": "v0_V"}
TARGET_MV = {"mean": 10.0, "discharge": 20.0, "charge": 20.0}  # V0 targets, MAE in mV


def lab_training_runs(temps: tuple[float, ...] = LAB_TEMPS) -> list:
    """The Table 3.3 analog's training runs at ``temps`` (of :data:`LAB_TEMPS`): the lab's random
    excitation, 2000 s, seed 100 + the temperature's index (cached by the lab)."""
    from nrmm.lab import run_signal

    return [
        run_signal("random", temperature_degC=t, seed=100 + LAB_TEMPS.index(t), duration_s=2000.0)
        for t in temps
    ]


def _validation_signals() -> dict[str, Any]:
    from nrmm.lab import run_signal

    out = {"temperature validation": run_signal("temperature-validation", 25.0, seed=0)}
    for t in (25.0, 20.0, 30.0):
        out[f"SoC validation {t:g} °C"] = run_signal("soc-validation", t, seed=0)
    return out


def _fit(name: str, tau_s: float, force: bool) -> dict[str, Any]:
    """Fit one model and save it as ``lab_<name>.json`` (cached with the code: a model file is
    refitted whenever ``src/nrmm`` changes)."""

    def compute() -> dict[str, Any]:
        train = lab_training_runs()
        t0 = time.process_time()
        structure = STRUCTURES[name]
        if structure is None:
            model: Any = Ecm2RcModel(dt_s=0.01).fit(train)
        else:
            model = LmnCellModel(structure, dt_s=0.01, relaxation_time_constant_s=tau_s).fit(train)
        cpu_s = time.process_time() - t0
        save_model(model, OUT / f"lab_{name}.json")
        print(f"  {name}: fitted in {cpu_s:.0f} CPU s", flush=True)
        return {"cpu_s": cpu_s, "coulombic_efficiency": model.coulombic_efficiency_,
                "n_samples": int(sum(len(t) for t in train))}  # fmt: skip

    force = force or not (OUT / f"lab_{name}.json").exists()
    return cached(f"lab_fit_{name}", force, compute, {"stage": "lab-fit", "model": name,
                                                      "tau_s": tau_s})  # fmt: skip


def ocv_check(model: Any) -> dict[str, Any]:
    """V0 per branch and their mean against the true OCV: MAE (mV) over SoC 0.1-0.9 per
    temperature of :data:`OCV_TEMPS`, and the curves at 25 °C."""
    from nrmm.lab.ocv import true_ocv

    lookup = lookup_tables(model, soc_grid=OCV_SOC, temperature_grid_degC=OCV_TEMPS)
    true = {"discharge": true_ocv(OCV_SOC, model.capacity_Ah_, "discharge"),
            "charge": true_ocv(OCV_SOC, model.capacity_Ah_, "charge"),
            "mean": true_ocv(OCV_SOC, model.capacity_Ah_)}  # fmt: skip
    mae, curves, error = {}, {}, {}
    for branch, key in BRANCHES.items():
        v0 = np.asarray(lookup[key])  # [soc, temperature]
        error[branch] = (1e3 * (v0 - true[branch][:, None])).tolist()  # mV, [soc, temperature]
        mae[branch] = [float(1e3 * np.mean(np.abs(v0[:, k] - true[branch])))
                       for k in range(len(OCV_TEMPS))]  # fmt: skip
        curves[branch] = {"v0_V": v0[:, OCV_TEMPS.index(25.0)].tolist(),
                          "true_V": true[branch].tolist()}  # fmt: skip
    return {"mae_mV": mae, "error_mV": error, "curves_25": curves, "lookup": lookup}


def stage_lab(force: bool) -> dict[str, Any]:
    from nrmm.battery.models.features import estimate_relaxation_time_constant
    from nrmm.lab import run_signal

    def tau() -> dict[str, Any]:
        step = run_signal("step", temperature_degC=25.0, seed=0)
        return estimate_relaxation_time_constant(step, min_rest_s=20.0)

    tau_s = cached("lab_tau", force, tau)["time_constant_s"]
    with ProcessPoolExecutor(2) as pool:  # two cores: two fits at a time
        results = pool.map(_fit, STRUCTURES, [tau_s] * len(STRUCTURES), [force] * len(STRUCTURES))
        fits = dict(zip(STRUCTURES, results, strict=True))

    def table33() -> dict[str, Any]:
        checks = _validation_signals()
        models = {name: load_model(OUT / f"lab_{name}.json") for name in STRUCTURES}
        out: dict[str, Any] = {
            name: {label: errors(model, [check]) for label, check in checks.items()}
            for name, model in models.items()
        }
        ocv = {name: ocv_check(m) for name, m in models.items() if STRUCTURES[name] is not None}
        return {
            "tau_s": tau_s,
            "models": out,
            "ocv": ocv,
            "fits": fits,
            "n_train_samples": next(iter(fits.values()))["n_samples"],
        }

    lab = cached("lab_table33", force, table33, {"stage": "lab-table33", "tau_s": tau_s,
                                                  "models": sorted(STRUCTURES)})  # fmt: skip
    return {**lab, "figure": str(_figure(lab["ocv"]))}  # a few seconds: drawn on every run


def _figure(ocv: dict[str, Any]) -> Path:
    """Free-run errors on the temperature validation signal (30 s moving RMS, so the slow
    drift and the load's spread both show) and the V0 curves against the true OCV."""
    from matplotlib.figure import Figure

    check = _validation_signals()["temperature validation"]
    fig = Figure(figsize=(10, 7), layout="constrained")
    ax_e, ax_v = fig.subplots(2, 1, height_ratios=[1, 1])
    t = check["time_s"].to_numpy(float) / 3600.0
    y = check["voltage_V"].to_numpy(float)
    window = np.ones(3000) / 3000  # 30 s at 100 Hz
    for name, color in (("ecm2rc", "C2"), ("gamma5", "C0"), ("gamma5-lowpass", "C1")):
        err = load_model(OUT / f"lab_{name}.json").simulate(check) - y
        mean = np.convolve(err, window, mode="same")
        rms = np.sqrt(np.convolve(err**2, window, mode="same"))
        ax_e.plot(t[::100], 1e3 * mean[::100], lw=1.0, color=color, label=f"{name}: 30 s mean")
        ax_e.plot(t[::100], 1e3 * rms[::100], lw=0.6, ls=":", color=color, label="30 s RMS")
    ax_e.axhline(0.0, color="k", lw=0.5)
    ax_e.set_ylabel("free-run error / mV")
    ax_e.set_xlabel("time / h")
    ax_e.set_title("virtual LFP cell, temperature validation signal")
    ax_e.legend(loc="upper left", fontsize=7, ncol=3)
    for n, name in enumerate(("gamma5", "gamma5-lowpass")):
        for branch, style in (("discharge", "--"), ("charge", ":")):
            curve = ocv[name]["curves_25"][branch]
            ax_v.plot(OCV_SOC, curve["v0_V"], style, color=f"C{n}", label=f"{name} V0 {branch}")
    for branch, style in (("discharge", "--"), ("charge", ":")):
        ax_v.plot(OCV_SOC, ocv["gamma5"]["curves_25"][branch]["true_V"], style, color="k",
                  lw=1.5, label=f"true OCV {branch}")  # fmt: skip
    ax_v.set_xlabel("SoC")
    ax_v.set_ylabel("voltage / V")
    ax_v.set_title("extracted V0 against the cell's true OCV, 25 °C")
    ax_v.legend(loc="lower right", fontsize=7, ncol=3)
    path = OUT / "lab_table33.png"
    fig.savefig(path, dpi=110)
    return path


def lab_markdown(lab: dict[str, Any]) -> list[str]:
    """The results page's body."""
    signals = list(next(iter(lab["models"].values())))
    names = list(lab["models"])
    etas = sorted({f["coulombic_efficiency"] for f in lab["fits"].values()})
    lines = [
        f"### Table 3.3 analog: virtual LFP cell, {lab['n_train_samples']} training samples, "
        f"τ = {lab['tau_s']:.1f} s",
        "",
        "Free-run NRMSE % (eq. 3.1) on each validation signal; the SoC counted with the charge "
        f"efficiency the capacity check measured ({', '.join(f'{e:.6f}' for e in etas)}). "
        "Target (the dissertation's Γ5 on Cell B: 2.22-2.40 %): ≤ 2.4 % on every signal.",
        "",
        "| model | " + " | ".join(signals) + " | worst | CPU s to fit |",
        "|---" * (len(signals) + 3) + "|",
    ]
    for name in names:
        values = [100 * lab["models"][name][s]["nrmse"] for s in signals]
        lines.append(f"| {name} | " + " | ".join(f"{v:.2f}" for v in values)
                     + f" | {max(values):.2f} | {lab['fits'][name]['cpu_s']:.0f} |")  # fmt: skip

    def ordering(signal: str) -> str:
        ranked = sorted(
            ("gamma3", "gamma4", "gamma5"), key=lambda m: lab["models"][m][signal]["nrmse"]
        )
        return " < ".join(ranked)

    order = {s: ordering(s) for s in signals}
    lines += ["", "Γ3/Γ4/Γ5 ordering as measured (best first): "
              + "; ".join(f"{s}: {o}" for s, o in order.items()) + "."]  # fmt: skip
    lines += [
        "",
        "### Extracted V0 against the virtual cell's true OCV",
        "",
        "Mean absolute error in mV over SoC 0.1-0.9 of each LMN's steady state at zero current "
        "(`interpret.lookup_tables`, per hysteresis branch and their mean) against "
        "`nrmm.lab.true_ocv`. Targets: the mean within 10 mV, each branch within 20 mV, at "
        "every temperature.",
        "",
        "| model | " + " | ".join(f"{b} {t:g} °C" for b in BRANCHES for t in OCV_TEMPS)
        + " | targets met |",
        "|---" * (2 + len(BRANCHES) * len(OCV_TEMPS)) + "|",
    ]  # fmt: skip
    for name, check in lab["ocv"].items():
        mae = check["mae_mV"]
        met = all(max(mae[b]) <= TARGET_MV[b] for b in BRANCHES)
        lines.append(f"| {name} | " + " | ".join(f"{v:.1f}" for b in BRANCHES for v in mae[b])
                     + f" | {'yes' if met else 'no'} |")  # fmt: skip
    lines += _v0_error_table(lab["ocv"]["gamma5-lowpass"], "gamma5-lowpass")
    lines += _r_int_table(lab["ocv"]["gamma5-lowpass"]["lookup"], "gamma5-lowpass")
    lines += ["", f"![free-run errors and extracted V0](img/{Path(lab['figure']).name})"]
    return lines


def _v0_error_table(check: dict[str, Any], name: str) -> list[str]:
    """V0 − true OCV (mV) per branch and temperature, every 0.1 of SoC: where the MAE comes
    from."""
    lines = ["", f"{name}: V0 − true OCV in mV by SoC (where the mean absolute errors above "
             "come from):", "",
             "| SoC | " + " | ".join(f"{b} {t:g} °C" for b in BRANCHES for t in OCV_TEMPS) + " |",
             "|---" * (1 + len(BRANCHES) * len(OCV_TEMPS)) + "|"]  # fmt: skip
    for n, soc in enumerate(OCV_SOC):
        if n % 2 == 0:
            cells = " | ".join(f"{check['error_mV'][b][n][k]:+.0f}" for b in BRANCHES
                               for k in range(len(OCV_TEMPS)))  # fmt: skip
            lines.append(f"| {soc:.1f} | {cells} |")
    return lines


def _r_int_table(lookup: dict[str, Any], name: str) -> list[str]:
    """The internal resistance the model holds (Fig. 2.8 analog), every 0.1 of SoC."""
    temps = lookup["temperature_degC"]
    r = {"dis": np.asarray(lookup["r_int_discharge_ohm"]),
         "ch": np.asarray(lookup["r_int_charge_ohm"])}  # fmt: skip
    lines = ["", f"### {name}: internal resistance (Fig. 2.8 analog)", "",
             "| SoC | " + " | ".join(f"R_int {k} {t:g} °C mΩ" for k in r for t in temps) + " |",
             "|---" * (1 + 2 * len(temps)) + "|"]  # fmt: skip
    for n, soc in enumerate(lookup["soc"]):
        if n % 2 == 0:
            cells = " | ".join(f"{1e3 * v:.1f}" for k in r for v in r[k][n])
            lines.append(f"| {soc:.2f} | {cells} |")
    return lines
