"""The ``index.html`` of ``nrmm demo``: its summary as one self-contained page.

Every table sits in a container that scrolls sideways when the window is narrower than the
table (``.table-wrap``), so a table never overflows the page; every figure scales to the page
width (``max-width: 100%``). The page is at most 1200 px wide.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import Any

__all__ = ["demo_html"]

_STYLE = """
*{box-sizing:border-box}
body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;line-height:1.4}
.table-wrap{max-width:100%;overflow-x:auto;margin:0.5em 0 1em}
table{border-collapse:collapse;font-size:0.9em}
th,td{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}
th{background:#f4f4f4;white-space:normal;vertical-align:bottom}
th:first-child,td:first-child{text-align:left}
img{max-width:100%;height:auto;display:block;margin:0.5em 0}
.stalled{color:#a00;background:#fee}
.note{color:#444;font-size:0.9em}
"""


def demo_html(summary: dict[str, Any]) -> str:
    """The page of a demo ``summary`` (as :func:`nrmm.reporting.demo.run_demo_report` returns)."""
    cell, machine = summary["cell"], summary["machine"]
    parts = [
        "<h1>nrmm demo</h1>",
        f'<p class="note">{html.escape(summary["description"])} Wall-clock time per part: '
        + ", ".join(f"{html.escape(k)} {v:.0f} s" for k, v in summary["timings_s"].items())
        + ".</p>",
        _bench(cell["bench"]),
        _models(cell["models"]),
        _estimation(cell["estimation"]),
        _machine(machine),
    ]
    body = "\n".join(parts)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>nrmm demo</title>
<style>{_STYLE}</style></head><body>
{body}
</body></html>
"""


def _table(
    header: Sequence[str], rows: Sequence[Sequence[str]], classes: Sequence[str] = ()
) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    lines = []
    for n, row in enumerate(rows):
        css = f' class="{classes[n]}"' if n < len(classes) and classes[n] else ""
        cells = "".join(f"<td>{html.escape(c)}</td>" for c in row)
        lines.append(f"<tr{css}>{cells}</tr>")
    return (
        f'<div class="table-wrap"><table><thead><tr>{head}</tr></thead><tbody>'
        + "".join(lines)
        + "</tbody></table></div>"
    )


def _image(name: str, alt: str) -> str:
    return f'<img src="{html.escape(name)}" alt="{html.escape(alt)}">'


def _num(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}g}"


def _pct(value: Any, signed: bool = False, decimals: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{100 * value:{'+' if signed else ''}.{decimals}f}"


def _with_change(row: dict[str, Any], key: str, decimals: int) -> str:
    """``value (change %)``; a stalled run has no change against the baseline."""
    change = row[f"{key}_change"]
    text = "stalled" if row["stalled"] else "–"
    return f"{row[key]:.{decimals}f} ({text if change is None else _pct(change, True, 1)})"


def _bench(bench: dict[str, Any]) -> str:
    rows = [
        [
            name,
            f"{r['duration_s']:.0f}",
            " .. ".join(f"{v:.3f}" for v in r["voltage_range_V"]),
            " .. ".join(f"{v:.1f}" for v in r["current_range_A"]),
            " .. ".join(f"{100 * v:.1f}" for v in r["soc_range"]),
            f"{r['temperature_rise_K']:.2f}",
        ]
        for name, r in bench["runs"].items()
    ]
    return (
        "<h2>1. The virtual LFP cell on the test bench</h2>"
        f"<p>Capacity check: {bench['capacity_Ah']:.3f} Ah (1C discharge). Both signals at a "
        "25 °C chamber after the procedure of section 3.1.1 (full charge, 1C to the signal's "
        "start SoC, 30 min rest), 100 Hz.</p>"
        + _table(
            ["run", "duration s", "voltage V", "current A", "SoC %", "temperature rise K"], rows
        )
        + _image(bench["figure"], "validation signal on the bench")
    )


def _models(models: dict[str, Any]) -> str:
    rows = [
        [
            v["description"],
            _pct(v["nrmse"]),
            f"{1e3 * v['rmse_V']:.1f}",
            f"{1e3 * v['max_abs_V']:.0f}",
        ]
        for v in models["validation"].values()
    ]
    return (
        "<h2>2. Cell models identified from the training run</h2>"
        "<p>Fitted on the random excitation, run free on the SoC validation signal "
        "(NRMSE: eq. 3.1).</p>"
        + _table(["model", "NRMSE %", "RMSE mV", "max error mV"], rows)
        + _image(models["figure"], "cell model validation: measured vs model")
    )


def _estimation(estimation: dict[str, Any]) -> str:
    rows = []
    for method, r in estimation["estimators"].items():
        t = r["tuning"]
        tuning = (
            f"q = {t['q']:g}, R = ({1e3 * t['r_V']:.0f} mV)²"
            if method == "ekf" or t["kind"] == "volts"
            else f"Q = {t['q']:g}, R = 25000"
        )
        entry = r["first_entry_time_s"]
        rows.append(
            [
                method,
                r["model"],
                tuning,
                "not entered" if entry is None else f"{entry:.1f}",
                _pct(r["rmse_after_entry"]),
                _pct(r["max_abs_after_entry"]),
                _pct(r["rmse"]),
                _pct(r["final_error"], signed=True),
            ]
        )
    band = 100 * estimation["band"]
    header = [
        "estimator", "model", "tuning", "first entry s", "RMSE after entry",
        "max after entry", "RMSE whole run", "final error",
    ]  # fmt: skip
    return (
        "<h2>3. SoC estimation on the validation run</h2>"
        f"<p>Both estimators start {100 * abs(estimation['start_error']):.0f} %-points below "
        f"the true SoC. Errors in %-points of SoC; after entry: from the first time within the "
        f"{band:.0f} % band. Each tuning was chosen among a few candidates on the training run "
        "(same wrong start), not on this one.</p>"
        + _table(header, rows)
        + _image(estimation["figure"], "true vs estimated SoC")
    )


def _machine(machine: dict[str, Any]) -> str:
    header = [
        "strategy", "SoC seen", "fuel g", "fuel at ΔSoC = 0 g", "Δ fuel at ΔSoC = 0 %",
        "CO g (Δ %)", "HC g (Δ %)", "NOx g (Δ %)", "soot g (Δ %)", "mean speed rpm", "EEC %",
        "ΔSoC %", "SoC est. RMSE %", "stalled",
    ]  # fmt: skip
    rows, classes = [], []
    for r in machine["rows"]:
        rows.append(
            [
                r["strategy"], r["soc_source"], f"{r['fuel_g']:.2f}",
                f"{r['fuel_corrected_g']:.2f}", _pct(r["fuel_corrected_g_change"], True),
                _with_change(r, "co_g", 3), _with_change(r, "hc_g", 3),
                _with_change(r, "nox_g", 2), _with_change(r, "soot_g", 4),
                f"{r['mean_speed_rpm']:.0f}", _pct(r["eec_share"], decimals=1),
                _pct(r["delta_soc"], True, 3), _pct(r["soc_estimation_rmse"]),
                "yes" if r["stalled"] else "no",
            ]
        )  # fmt: skip
        classes.append("stalled" if r["stalled"] else "")
    dp = machine["dp"]
    return (
        f"<h2>4. The machine on {html.escape(machine['cycle'])}</h2>"
        f"<p>{machine['n_repeats']} pass(es) of the {machine['cycle_duration_s']:.1f} s cycle "
        "back to back, figures per pass (Table 5.3 style: changes against the conventional "
        "machine). The hybrids run with the onboard BMS in the loop: they see its SoC "
        f"estimate (<code>{html.escape(machine.get('soc_source', 'true'))}</code>) from the "
        "pack's measured current, voltage and temperature; ΔSoC is the "
        "plant's true change. Fuel at ΔSoC = 0: fuel − λ ΔSoC with the DP's marginal value of "
        f"charge λ = {machine['soc_value_g']:.0f} g per unit SoC. dp: the offline optimum at a "
        f"{dp['step_s']:g} s step on the ECMS run's speed (model fuel "
        f"{dp['model_fuel_g_per_cycle']:.2f} g per pass, solved in {dp['solve_time_s']:.1f} s), "
        "replayed on the true SoC. EEC: the ISG's share of the energy converted.</p>"
        + _table(header, rows, classes)
        + _image(machine["figures"]["time_series"], "time series of the runs")
        + _image(machine["figures"]["bsfc"], "engine operating points on the BSFC map")
    )
