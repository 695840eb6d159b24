"""The results page of the Panasonic SoC stages of ``experiments/exp_soc.py`` (their tables, the
target verdicts and the figure), from the stages' cached results."""

from __future__ import annotations

from typing import Any

import numpy as np
from _soc_models import OBSERVER_LMN
from _soc_panasonic import ABLATION_P, ROBUST_LIMIT, SAME, SOC_MARGIN, TARGET


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.2f}"


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.0f}"


def _score_text(value: float) -> str:
    return _pct(value) if np.isfinite(value) else "not entered"


def _verdict(ok: bool) -> str:
    return "yes" if ok else "**no**"


def _choice_text(grid: list[dict[str, Any]]) -> str:
    """How the setting was chosen: among the admissible ones, or by the smallest worst case."""
    if any(g["worst_fault"] <= ROBUST_LIMIT for g in grid):
        return "the chosen one has the smallest mean over the clean and the offset files."
    best = min(g["worst_fault"] for g in grid)
    return (
        f"**no setting is admissible** (the smallest worst case is {_score_text(best)} %), so "
        "the chosen one has the smallest worst case."
    )


def report(results: dict[str, dict[str, Any]], command: str, figure_dir) -> list[str]:
    """Markdown of the three Panasonic stages (those present) and the figure they refer to."""
    from _results import markdown_table

    from nrmm.reporting.soc_plots import plot_soc_runs

    lines: list[str] = []
    tun = results.get("pan-tuning")
    if tun:
        ch = tun["chosen"]
        lines += [
            "### Panasonic 18650PF: tuning on training data",
            "",
            f"`{command} --stage pan-tuning`. Leave one cycle out: each of Cycle_1..4 at "
            "0/10/25 °C estimated with the models fitted on the other three. Every "
            "setting scored by the mean RMSE after the first entry into the 2 % band over these "
            "twelve files, from SoC 50 % (a file not entering within 300 s disqualifies it). "
            "R from a multiple (r) of the LMNs' free-run voltage RMSE on the cycles they have "
            "not seen, "
            f"{1e3 * tun['sigma_v_V']:.1f} mV. "
            "The same files with a current offset of ±1 % of full scale: a setting is admissible "
            f"when its RMSE after entry stays ≤ {100 * ROBUST_LIMIT:.0f} % on each; "
            f"{_choice_text(tun['grid'])} "
            f"Chosen: fuzzy q = {ch['q']:g} per sample, slope exponent p = {ch['p']:g}, "
            f"hand-over ratio h = {ch['h']:g}, r = {ch['r_scale']:g}, {ch['iterations']} "
            "start-up updates per sample; "
            f"EKF SoC process noise {ch['ekf_q_soc']:g}. "
            "Errors in % SoC.",
            "",
        ]
        rows = [[f"{g['q']:g}", f"{g['p']:g}", f"{g['h']:g}", f"{g['r_scale']:g}",
                 _score_text(g["score"]),
                 _score_text(g["score_with_faults"]), _score_text(g["worst_fault"])]
                for g in tun["grid"]]  # fmt: skip
        rows += [[f"EKF {g['q_soc']:g}", "", "", "", _score_text(g["score"]), "", ""]
                 for g in tun["ekf_grid"]]  # fmt: skip
        header = ["q", "p", "h", "r", "mean RMSE after entry, Cycle_1..4", "mean with ±1 % offset",
                  "worst with ±1 % offset"]  # fmt: skip
        lines += [markdown_table(header, rows), ""]
        rows = [[n, _score_text(v["score"]),
                 str(sum(not r["entered_in_time"] for r in v["runs"]))]
                for n, v in tun["from_empty"].items()]  # fmt: skip
        lines += [
            "Start-up measurement updates per sample at the chosen q, p, h, from SoC 0 % on "
            f"the same files (the OCV is steepest there); chosen: {ch['iterations']}.",
            "",
            markdown_table(
                ["updates", "mean RMSE after entry", "files not entered in 300 s"], rows
            ),
            "",
        ]
        ekf_runs = min(tun["ekf_grid"], key=lambda g: g["score"])["runs"]
        per_file = zip(tun["chosen_runs"], tun["mean_gain_runs"], ekf_runs, strict=True)
        rows = [[f["file"], _pct(f["rmse_after_entry"]), _pct(m["rmse_after_entry"]),
                 _pct(e["rmse_after_entry"])] for f, m, e in per_file]  # fmt: skip
        lines += [
            "Per tuning file at the chosen setting, from 50 % (each estimated with the models "
            "that have not seen its cycle):",
            "",
            markdown_table(["file", "fuzzy", "fuzzy, mean gain", "EKF"], rows),
            "",
        ]
    val = results.get("pan-validation")
    if val:
        lines += _validation_lines(val, command)
        panels = []
        for c in val["cases"]:
            if (c["temperature"], c["cycle"]) == ("0degC", "NN"):
                tr = c["traces"]
                panels.append({
                    "title": f"Panasonic {c['temperature']} {c['cycle']} from SoC 50 %",
                    "time_s": tr["fuzzy"]["time_s"], "soc_reference": tr["fuzzy"]["soc_reference"],
                    "estimates": {k: v["soc"] for k, v in tr.items()},
                })  # fmt: skip
        if panels:
            plot_soc_runs(panels, figure_dir / "soc_panasonic.png")
            lines += ["![SoC, Panasonic NN at 0 °C](img/soc_panasonic.png)", ""]
    volt = results.get("pan-voltage")
    if volt:
        lo, hi = volt.get("mid_range", (0.3, 0.9))
        rows = [[r["file"], f"{1e3 * r['lmn_rmse_V']:.1f}", f"{1e3 * r['ecm_rmse_V']:.1f}",
                 f"{1e3 * r['lmn_bias_V']:+.1f}" if "lmn_bias_V" in r else "-",
                 f"{1e3 * r['ecm_bias_V']:+.1f}" if "ecm_bias_V" in r else "-"]
                for r in volt["rows"]]  # fmt: skip
        header = ["file", f"LMN {OBSERVER_LMN.name} RMSE", "ecm2rc RMSE", "LMN mean",
                  "ecm2rc mean"]  # fmt: skip
        lines += [
            f"Free-run voltage error of the two models on these files (`{command} --stage "
            f"pan-voltage`), mV: the RMSE, and the mean (model − measured) where the reference "
            f"SoC lies in {100 * lo:.0f}..{100 * hi:.0f} %, a bias the fuzzy observer's "
            "correction turns into an SoC error of bias / OCV slope:",
            "",
            markdown_table(header, rows),
            "",
        ]
    rob = results.get("pan-robustness")
    if rob:
        lines += _robustness_lines(rob, command)
    if val or rob:
        lines += _falls_short_lines(val, rob)
    return lines


def _ablation_pairs(val: dict[str, Any]) -> list[tuple[str, list[float], list[float]]]:
    """RMSE after entry from 50 % with the blended and with the mean gains, per file."""

    def rmse(c: dict[str, Any], key: str) -> float:
        return (c["starts"]["0.5"]["fuzzy"] if key == "chosen" else c[key])["rmse_after_entry"]

    cases = val["cases"]
    return [
        ("the chosen observer", [rmse(c, "chosen") for c in cases],
         [rmse(c, "fuzzy_mean_gain") for c in cases]),
        (f"p = {ABLATION_P:g}", [rmse(c, "fuzzy_sloped_validity") for c in cases],
         [rmse(c, "fuzzy_sloped_mean") for c in cases]),
    ]  # fmt: skip


def _falls_short_lines(val: dict[str, Any] | None, rob: dict[str, Any] | None) -> list[str]:
    """The page's "what falls short" of the Panasonic stages, from their results."""
    bullets = []
    if val:
        missed, over, worse, internal = [], 0, 0, []
        for c in val["cases"]:
            for start, pair in c["starts"].items():
                f, e = pair["fuzzy"], pair["ekf"]
                internal.append(f.get("max_soc_internal", float("nan")))
                if _target_met(f, e):
                    continue
                missed.append(f"{c['temperature']} {c['cycle']} from {100 * float(start):.0f} %")
                rmse = f["rmse_after_entry"]
                over += rmse is None or rmse > TARGET
                worse += rmse is None or (e["rmse_after_entry"] is not None
                                          and rmse > e["rmse_after_entry"])  # fmt: skip
        n_runs = sum(len(c["starts"]) for c in val["cases"])
        if missed:
            bullets.append(
                f"- **Validation target missed in {len(missed)} of {n_runs} runs** "
                f"({'; '.join(missed)}): above {100 * TARGET:.0f} % in {over}, above the EKF in "
                f"{worse}. The observer is the LMN's free run corrected, so the LMN's voltage "
                "error on these files (`pan-voltage`) is its limit."
            )
        else:
            bullets.append(f"- The validation target is met in all {n_runs} runs.")
        for what, blended, mean in _ablation_pairs(val):
            apart = max(abs(a - b) for a, b in zip(blended, mean, strict=True))
            better = sum(a < b - SAME for a, b in zip(blended, mean, strict=True))
            bullets.append(
                f"- The blended local gains against their mean ({what}): the same RMSE after "
                "entry on every file (the local gains are equal)."
                if apart < SAME
                else f"- The blended local gains against their mean ({what}): better on {better} "
                f"of {len(mean)} files, RMSE after entry apart by {100 * apart:.2f} % SoC at most."
            )
        bullets.append(
            f"- The internal SoC reached {100 * max(internal):.1f} % at most on these runs (its "
            f"box ends at {100 * (1 + SOC_MARGIN):.0f} %): at rest at full charge the LMN's rest "
            "voltage lies below the measured one, so the correction pushes the state against "
            "the bound."
        )
    if rob:
        failed = [f"{r['file']} {r['fault']}" for r in rob["rows"] if not _robust(r["fuzzy"])]
        nan = sum(not r["fuzzy"]["finite"] for r in rob["rows"])
        text = "; ".join(failed) if failed else "none"
        bullets.append(
            f"- Under the sensor faults {len(failed)} of {len(rob['rows'])} runs exceed "
            f"{100 * ROBUST_LIMIT:.0f} % ({text}); {nan} produced a NaN."
        )
    return ["### What falls short on the Panasonic cell", "", *bullets, ""]


def _robust(f: dict[str, Any]) -> bool:
    """Never NaN, entered, RMSE after entry ≤ :data:`ROBUST_LIMIT`."""
    rmse = f["rmse_after_entry"]
    return bool(f["finite"] and f["entered_in_time"] and rmse is not None and rmse <= ROBUST_LIMIT)


def _target_met(f: dict[str, Any], e: dict[str, Any]) -> bool:
    """Fuzzy entered within 300 s, its RMSE after entry ≤ 1 % and ≤ the EKF's."""
    rmse, rmse_ekf = f["rmse_after_entry"], e["rmse_after_entry"]
    if not f["entered_in_time"] or rmse is None or rmse > TARGET:
        return False
    return rmse_ekf is None or rmse <= rmse_ekf


def _validation_lines(val: dict[str, Any], command: str) -> list[str]:
    from _results import markdown_table

    rows, ablation, worse = [], [], 0
    for c in val["cases"]:
        label = f"{c['temperature']} {c['cycle']}"
        for start, pair in c["starts"].items():
            f, e = pair["fuzzy"], pair["ekf"]
            ok = _target_met(f, e)
            worse += not ok
            rows.append([
                label, f"{100 * float(start):.0f} %", _seconds(f["first_entry_time_s"]),
                _pct(f["rmse_after_entry"]), _pct(f["max_abs_after_entry"]),
                _seconds(e["first_entry_time_s"]), _pct(e["rmse_after_entry"]),
                _pct(e["max_abs_after_entry"]), _verdict(ok),
            ])  # fmt: skip
        ablation.append([
            label, _pct(c["starts"]["0.5"]["fuzzy"]["rmse_after_entry"]),
            _pct(c["fuzzy_mean_gain"]["rmse_after_entry"]),
            _pct(c["fuzzy_sloped_validity"]["rmse_after_entry"]),
            _pct(c["fuzzy_sloped_mean"]["rmse_after_entry"]),
            _pct(c["fuzzy_dissertation_q"]["rmse_after_entry"]),
            _seconds(c["fuzzy_dissertation_q"]["first_entry_time_s"]),
        ])  # fmt: skip
    g = val["gains"]
    k, k_s, b = np.abs(g["k_soc"]), np.abs(g["k_soc_sloped"]), np.abs(g["slopes"])
    header = ["file", "start", "fuzzy entry / s", "fuzzy RMSE", "fuzzy max", "EKF entry / s",
              "EKF RMSE", "EKF max", "target met"]  # fmt: skip
    ablation_header = ["file", "blended local gains", "mean gain",
                       f"p = {ABLATION_P:g}: blended", f"p = {ABLATION_P:g}: mean gain",
                       "Q = I, R = 25000 (dissertation)", "its entry / s"]  # fmt: skip
    return [
        "### Panasonic 18650PF: validation files",
        "",
        f"`{command} --stage pan-validation`. Models fitted on Cycle_1..4; fuzzy observer on "
        f"the `{OBSERVER_LMN.name}` LMN with the tuned process noise, EKF on `ecm2rc`. "
        "Entry: first "
        "time within 2 % (s); RMSE / max after entry in % SoC. Target: fuzzy entered within "
        f"300 s, RMSE after entry ≤ the EKF's and ≤ 1 %: missed in {worse} of {len(rows)} runs.",
        "",
        markdown_table(header, rows),
        "",
        "**The blending earns its keep?** The local OCV slopes range "
        f"{b.min():.3g} .. {b.max():.3g} (normalised volt per SoC fraction); the local SoC "
        f"gains of the chosen observer (p = {val['chosen']['p']:g}) {k.min():.3g} .. "
        f"{k.max():.3g} (per normalised volt), with p = {ABLATION_P:g} {k_s.min():.3g} .. "
        f"{k_s.max():.3g} (correlation of |gain| and |slope| {g['slope_gain_correlation']:.2f}). "
        "Ablation from 50 %, RMSE after entry in % SoC, at the chosen q and h, and with "
        f"p = {ABLATION_P:g}:",
        "",
        markdown_table(ablation_header, ablation),
        "",
    ]


def _robustness_lines(rob: dict[str, Any], command: str) -> list[str]:
    from _results import markdown_table

    header = ["file", "fault", "fuzzy entry / s", "fuzzy RMSE", "fuzzy max", "finite",
              "target met"]  # fmt: skip
    rows, failed = [], 0
    for r in rob["rows"]:
        f = r["fuzzy"]
        ok = _robust(f)
        failed += not ok
        rows.append([r["file"], r["fault"], _seconds(f["first_entry_time_s"]),
                     _pct(f["rmse_after_entry"]), _pct(f["max_abs_after_entry"]),
                     "yes" if f["finite"] else "**NaN**",
                     _verdict(ok)])  # fmt: skip
    return [
        "### Panasonic 18650PF: sensor faults",
        "",
        f"`{command} --stage pan-robustness`. The validation files from 50 %, one fault at a "
        "time on the measured signals (offsets of the file's largest current; the stuck "
        "voltage in the middle of the longest record). Target: RMSE after entry ≤ 2 % and never "
        f"a NaN: missed in {failed} of {len(rows)} runs. Errors in % SoC.",
        "",
        markdown_table(header, rows),
        "",
    ]
