"""The results-page sections of ``experiments/exp_soc.py`` for the virtual cell, the module
and the thermal model (the Panasonic sections are in ``_soc_panasonic.py``): markdown tables
and the figures they show, from the stages' cached results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["report", "report_extra"]


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.2f}"


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.0f}"


def report(results: dict[str, dict[str, Any]], command: str, out: Path) -> str:
    """Markdown of the ``lab``, ``module`` and ``thermal`` stages (those present); writes
    ``out/soc.md`` and the lab figure."""
    from nrmm.reporting.soc_plots import plot_soc_runs

    lines: list[str] = []
    if "lab" in results:
        lab = results["lab"]
        lines += [
            "### Virtual LFP cell (25 °C)",
            "",
            f"`{command} --stage lab`: Γ5 (M = 10) and ecm2rc trained on {lab['train']}; "
            f"estimated on the {lab['check']} (shortened: lab time is expensive), fuzzy and "
            f"EKF from SoC {100 * lab['initial_soc']:.0f} % "
            f"(true {100 * lab['true_initial_soc']:.0f} %), coulomb counting from the true "
            "start with +1 % full-scale offset. The Γ5's free-run voltage RMSE on this signal: "
            f"{1e3 * lab['lmn_free_run_rmse_V']:.0f} mV.",
            "",
            "| method | RMSE | first in 2 % / s | RMSE after | max after | CPU s |",
            "|---|---|---|---|---|---|",
        ]
        labels = (
            ("fuzzy", "fuzzy Q = 1"),
            ("fuzzy_low_q", f"fuzzy Q = {lab['lab_q']:g}"),
            ("ekf", "EKF"),
            ("coulomb_offset", "CC +1 %"),
        )
        for key, label in labels:
            e = lab[key]
            lines.append(
                f"| {label} | {_pct(e['rmse'])} | {_seconds(e['first_entry_time_s'])} | "
                f"{_pct(e['rmse_after_entry'])} | {_pct(e['max_abs_after_entry'])} | "
                f"{e['cpu_s']:.1f} |"
            )
        lines.append("")
        panel = {
            "title": "virtual LFP cell, SoC validation 25 °C",
            "time_s": lab["traces"]["ekf"]["time_s"],
            "soc_reference": lab["traces"]["ekf"]["soc_reference"],
            "estimates": {k: v["soc"] for k, v in lab["traces"].items()},
        }
        plot_soc_runs([panel], out / "soc_lab.png")
        lines += ["![virtual cell](img/soc_lab.png)", ""]
    if "module" in results:
        lines += _module_lines(results["module"], command, out)
    if "thermal" in results:
        th = results["thermal"]
        lines += [
            "### Thermal model (eq. 2.24) on the Panasonic cell",
            "",
            f"`{command} --stage thermal`: c_p and h_out fitted on the 25 °C Cycle_1 and Cycle_2 "
            "records (R_int from the Panasonic LMN at the reference SoC, the measured cell "
            "temperature and current), their mean validated on HWFTa and NN (free run from the "
            "first measured temperature, measured ambient).",
            "",
            "| fitted on | c_p / (W·s/K) | h_out / (W/K) | RMSE / K |",
            "|---|---|---|---|",
        ]
        for name, f in th["fits"].items():
            lines.append(
                f"| {name} | {f['c_p_J_K']:.1f} | {f['h_out_W_K']:.3f} | {f['rmse_K']:.2f} |"
            )
        lines += [
            f"| mean | {th['c_p_J_K']:.1f} | {th['h_out_W_K']:.3f} | |",
            "",
            "| validated on | RMSE / K | max / K | measured rise / K |",
            "|---|---|---|---|",
        ]
        for name, c in th["checks"].items():
            lines.append(
                f"| {name} | {c['rmse_K']:.2f} | {c['max_abs_K']:.2f} | {c['rise_K']:.2f} |"
            )
        lines.append("")
        if th.get("virtual"):
            lines += [
                "Virtual LFP cell (PyBaMM lumped thermal model with the dissertation's Cell B: "
                "c_p = 833.34 W·s/K, h_out = 3.686 W/K), R_int from the lab Γ5 of the `lab` stage:",
                "",
                "| fitted on | c_p / (W·s/K) | h_out / (W/K) | RMSE / K |",
                "|---|---|---|---|",
            ]
            for name, f in th["virtual"].items():
                lines.append(
                    f"| {name} | {f['c_p_J_K']:.1f} | {f['h_out_W_K']:.3f} | {f['rmse_K']:.3f} |"
                )
            lines.append("")
    (out / "soc.md").write_text("\n".join(lines))
    return "\n".join(lines)


def _module_lines(mod: dict[str, Any], command: str, out: Path) -> list[str]:
    """The Table 3.4 analog: the class spread, then Σ1..Σ4 per training set."""
    cfg, spread = mod["config"], mod["spread"]
    low, high = mod["check_crate"]
    lines = [
        "### Module models Σ1..Σ4 (Table 3.4 analog)",
        "",
        f"`{command} --stage module`: virtual {cfg['n_series']}S{cfg['n_parallel']}P module of "
        f"{cfg['n_series'] * cfg['n_parallel']} cells drawn with capacity σ "
        f"{100 * cfg['capacity_sd']:.0f} % and DC-resistance σ {100 * cfg['resistance_sd']:.0f} % "
        f"(seed {cfg['seed']}; drawn: {100 * spread['capacity_sd']:.2f} % and "
        f"{100 * spread['dc_resistance_sd']:.2f} %), {cfg['n_classes']} representative-cell "
        f"classes (capacity factors {spread['classes'][0]['capacity_factor']:.3f} .. "
        f"{spread['classes'][-1]['capacity_factor']:.3f}), connection resistance "
        f"{1e3 * cfg['connection_resistance_ohm']:.0f} mΩ, voltage sensor offset "
        f"{mod['voltage_offset_V']} V; the lab cell's Γ5 "
        f"(`{mod.get('cell_model', out / 'lab_gamma5.json')}`). Validated on the "
        f"{mod['check']} ({low:.1f}C .. +{high:.1f}C), never trained on. NRMSE as eq. 3.1 "
        "(RMSE over the measured range); dissertation: 2.60 / 1.35 / 1.30 / 1.26 %. The "
        "module resistance a Σ on the nominal cell should find (connection resistance plus the "
        "classes' contact-resistance excess): "
        f"{1e3 * spread['expected_resistance_ohm']:.1f} mΩ; the offset "
        f"{mod['voltage_offset_V']} V.",
        "",
    ]
    for name, rows in mod["models"].items():
        lines += [
            f"{mod['train'][name][:1].upper()}{mod['train'][name][1:]}:",
            "",
            "| model | MSE / V² | NRMSE / % | max / V | train NRMSE / % | R / mΩ | V_off / V |",
            "|---|---|---|---|---|---|---|",
        ]
        for kind, r in rows.items():
            if kind == "sigma4":
                res = (
                    f"{1e3 * r['resistance_charge_ohm']:.1f} / "
                    f"{1e3 * r['resistance_discharge_ohm']:.1f}"
                )
                off = f"{r['offset_charge_V']:.3f} / {r['offset_discharge_V']:.3f}"
            else:
                res, off = f"{1e3 * r['resistance_ohm']:.1f}", f"{r['offset_V']:.3f}"
            lines.append(
                f"| Σ{kind[-1]} | {r['mse']:.3g} | {100 * r['nrmse']:.2f} | {r['max_abs']:.3f} | "
                f"{100 * r['train_nrmse']:.2f} | {res} | {off} |"
            )
        lines.append("")
    lines += [
        "What limits Σ2..Σ4, per cell model, on the validation signal: the RMS of the module "
        "terms a Σ can remove (R I + V_off at the expected R) against the cell model's error "
        "(n V_model against the true class cells Σ n_k V_k, sensors excluded), the share of that "
        "error's mean square a least-squares R I + V_off on the validation itself would remove, "
        "and its mean per current bin (share of samples):",
        "",
        "| cell model | module terms RMS / V | model error RMS / V | mean / V | absorbable / % "
        "| mean error per current bin / V |",
        "|---|---|---|---|---|---|",
    ]
    for name, diag in mod["diagnosis"].items():
        bins = ", ".join(
            f"{b['from_C']:g}..{b['to_C']:g}C: {b['mean_error_V']:+.1f} ({100 * b['share']:.0f} %)"
            for b in diag["bins"]
            if b["mean_error_V"] is not None
        )
        lines.append(
            f"| {name} | {diag['terms_rms_V']:.1f} | {diag['gamma_error_rms_V']:.1f} | "
            f"{diag['gamma_error_mean_V']:+.1f} | {100 * diag['absorbed_share']:.0f} | {bins} |"
        )
    lines += ["", _choice_line(mod["choice"], mod["chosen_cell_model"]), ""]
    return lines


def _choice_line(choice: dict[str, Any], chosen: str) -> str:
    """The Σ (and cell model) the SoC estimation uses, chosen on the training signal."""
    parts = []
    for name, c in choice.items():
        scores = ", ".join(f"Σ{k[-1]} {100 * v:.2f} %" for k, v in c["held_out_nrmse"].items())
        parts.append(f"{name}: {scores}")
    best = choice[chosen]["best"]
    return (
        "Cell model and Σ for the module SoC estimation, chosen on the random training signal "
        "(threefold cross-validation: each Σ fitted on two thirds, NRMSE on the third left "
        "out, mean over the three): " + "; ".join(parts) + f". Chosen: {chosen} with Σ{best[-1]}."
    )


def report_extra(
    results: dict[str, dict[str, Any]], command: str, out: Path, lab_q: float, module_offset: float
) -> str:
    """``out/soc_extra.md``: the module SoC and several-temperature stages (tables and plots);
    ``lab_q`` the small process noise of the lab runs, ``module_offset`` the module observer's
    start below the true SoC."""
    from nrmm.reporting.soc_plots import plot_soc_runs

    lines: list[str] = []
    if "module-soc" in results:
        mod = results["module-soc"]
        cfg = mod["config"]
        lines += [
            "### Module SoC estimation (Fig. 3.20/3.21 analog)",
            "",
            f"`{command} --stage module-soc`: virtual {cfg['n_series']}S{cfg['n_parallel']}P "
            f"module ({cfg['n_classes']} cell classes, {cfg['connection_resistance_ohm']} Ω "
            f"connection resistance, {mod['voltage_offset_V']} V sensor offset), "
            f"{mod['check']} (true start {100 * mod['true_initial_soc']:.1f} %). The fuzzy "
            f"observer runs on the lab Γ5 (`{mod['cell_model']}`) or the other cell models of "
            "the module section with the cell signals of the Σ "
            "relation: I_cell = I / p, V_cell = (V − R I − V_off) / n, R and V_off identified "
            "on the module stage's random training set. Errors in % SoC.",
            "",
            "| cell model | Σ relation | Q | start / % | RMSE | enter 2 % / s | "
            "RMSE / max after entry | enter and stay / s | final |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in mod["runs"]:
            lines.append(
                f"| {r['cell_model']} | Σ{r['relation'][-1]} | {r['q']:g} "
                f"| {100 * r['initial_soc']:.1f} | {_pct(r['rmse'])} | "
                f"{_seconds(r['first_entry_time_s'])} | {_pct(r['rmse_after_entry'])} / "
                f"{_pct(r['max_abs_after_entry'])} | {_seconds(r['convergence_time_s'])} | "
                f"{_pct(r['final_error'])} |"
            )
        best = mod["best_relation"]
        tuning = ", ".join(
            f"Q = {r['q']:g}: {_pct(r['rmse_after_entry'])} "
            f"(entry {_seconds(r['first_entry_time_s'])} s)"
            for r in mod["q_tuning"]
        )
        lines += [
            "",
            f"The observer's Q for {mod['chosen_cell_model']} and Σ{best[-1]}, tuned on the "
            "random training signal itself (from its true start − 30 %; RMSE after entry, % SoC, "
            f"among the Q that enter the band within {mod['entry_limit_s']:.0f} s): "
            f"{tuning}; chosen Q = {mod['tuned_q']:g}.",
            "",
            f"Q sweep and convergence through {mod['chosen_cell_model']} and Σ{best[-1]} "
            "(chosen on the training signal, see the module section):",
            "",
            "| Q | start / % | RMSE | enter 2 % / s | RMSE / max after entry | "
            "enter and stay / s | final |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in mod["q_runs"] + mod["convergence"]:
            start = r.get("initial_soc", mod["true_initial_soc"] - module_offset)
            lines.append(
                f"| {r['q']:g} | {100 * start:.0f} | {_pct(r['rmse'])} | "
                f"{_seconds(r['first_entry_time_s'])} | {_pct(r['rmse_after_entry'])} / "
                f"{_pct(r['max_abs_after_entry'])} | {_seconds(r['convergence_time_s'])} | "
                f"{_pct(r['final_error'])} |"
            )
        lines.append("")
        panels = []
        for title, runs, key in (
            ("module, Q sweep", mod["q_runs"], "soc"),
            ("module, SoC_init 0 % / 200 %", mod["convergence"], "soc_internal"),
        ):
            first = runs[0]["trace"]
            panels.append({
                "title": title, "time_s": first["time_s"], "soc_reference": first["soc_reference"],
                "estimates": {f"Q = {r['q']:g}, start {100 * r.get('initial_soc', 0):.0f} %"
                              if "initial_soc" in r else f"Q = {r['q']:g}": r["trace"][key]
                              for r in runs},
            })  # fmt: skip
        plot_soc_runs(panels, out / "soc_module.png")
        lines += ["![module SoC](img/soc_module.png)", ""]
    if "lab-temps" in results:
        lt = results["lab-temps"]
        lines += [
            "### Virtual LFP cell at several temperatures",
            "",
            f"`{command} --stage lab-temps`: {lt['check']}, fuzzy observer from SoC − 30 %. "
            "Errors in % SoC.",
            "",
            "| θ / °C | model | free-run RMSE / mV | Q | RMSE | enter 2 % / s | "
            "RMSE / max after entry | enter and stay / s | final |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c in lt["cases"]:
            for key in (f"q_{lab_q:g}", "q_1"):
                e = c[key]
                lines.append(
                    f"| {c['temperature_degC']:.0f} | {c['model']} | "
                    f"{1e3 * c['free_run_rmse_V']:.1f} | {key[2:]} | {_pct(e['rmse'])} | "
                    f"{_seconds(e['first_entry_time_s'])} | {_pct(e['rmse_after_entry'])} / "
                    f"{_pct(e['max_abs_after_entry'])} | {_seconds(e['convergence_time_s'])} | "
                    f"{_pct(e['final_error'])} |"
                )
        lines.append("")
        panels = []
        for c in lt["cases"]:
            if "M = 30" not in c["model"]:
                continue
            first = next(iter(c["traces"].values()))
            panels.append({"title": f"virtual LFP cell {c['temperature_degC']:.0f} °C, "
                                    f"{c['model']}",
                           "time_s": first["time_s"], "soc_reference": first["soc_reference"],
                           "estimates": {k: v["soc"] for k, v in c["traces"].items()}})  # fmt: skip
        if panels:
            plot_soc_runs(panels, out / "soc_lab_temps.png")
            lines += ["![cell temperatures](img/soc_lab_temps.png)", ""]
    if lines:
        (out / "soc_extra.md").write_text("\n".join(lines))
    return "\n".join(lines)
